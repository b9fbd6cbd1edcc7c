# fruitloc YOLO-seg recipe of the calyx stage, version 2: `fruitloc train --backend yolo --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# Goes on from the shipped calyx crop model (yolo_calyx_crops.yaml) with half of the scenes
# rendered with carved apples (a real calyx basin and, opposite it, a stalk cavity: the RGB-D
# renderer's colour): basins seen obliquely or partly, and stalk cavities as negatives, which
# the stereo renderer's shaded spheres never showed it. Every variety and light, camera effects.
# Rendered only: the real tiles' calyxes are not labelled. Local weights only: nothing is
# downloaded. Ultralytics is AGPL-3.0; the starting weights descend from a model trained on
# applebbch81, which must be credited "AppleBBCH81, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes

data:
  real_root: null                # real tiles have no calyx labels
  synthetic_count: 600           # rendered 640 px scenes, one crop per apple -> train
  synthetic_val_count: 40        # more scenes' crops -> val (monitoring only)
  synthetic_seed: 3000           # not the pose benchmark's (0, 1), the apple model's (1000), synth_dev (2000)
  tile_px: 640
  crop_px: 128                   # crop side: the calyx is 30-40 px across there
  crop_min_calyx_px: 20          # partly visible basins are smaller
  carved_fraction: 0.5
  lightings: [day, overcast, night, sun, backlight]
  varieties: [red, bicolour, yellow, green]
  camera_effects: true

train:
  epochs: 10
  imgsz: 128                     # the crop size, on a GPU too
  imgsz_cpu: 128
  batch: 32
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 100
  init_weights: src/fruitloc/models/calyx_crop128_yolo11n_seg.onnx   # the shipped calyx stage
  extra:
    mosaic: 0.0                  # a mosaic of four crops would shrink the calyx again
    scale: 0.2                   # the crop already fixes the apple's size
    close_mosaic: 0
    warmup_epochs: 1             # the weights are trained already: a short warm-up
    hsv_h: 0.1                   # hue jitter: red, yellow and green skins
    hsv_s: 0.6
    hsv_v: 0.5

export:
  opset: 17
  weights: last                  # the final epoch (no choice made on the monitoring crops)
