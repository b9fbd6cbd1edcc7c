# fruitloc YOLO-seg recipe, the calyx stage taught small calyxes: `fruitloc train --backend yolo --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# Goes on from the shipped calyx model (yolo_calyx_crops.yaml, trained into out/calyx_crops)
# on crops of the same 600 rendered scenes, now also of apples with 30-149 visible pixels
# (as the whole-view labels keep apples) and with calyxes labelled from 8 crop pixels instead
# of 30: the rendered test views label calyxes from 12 view pixels, and a fifth of them are
# under 30, which the shipped model was never taught (bench/calyx_sizes.py).
# Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; the starting weights were trained on applebbch81, which must be
# credited "AppleBBCH81, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes

data:
  real_root: null                # real tiles have no calyx labels
  synthetic_count: 600           # rendered 640 px scenes, one crop per apple -> train
  synthetic_val_count: 40        # more scenes' crops -> val (monitoring only)
  synthetic_seed: 0              # not seed 1000 (the red-only model's test views; docs/development.md)
  tile_px: 640
  crop_px: 128
  crop_min_apple_px: 30          # the whole-view labels' floor for apples
  crop_min_calyx_px: 8           # in crop pixels (the shipped model: 30)

train:
  epochs: 10
  imgsz: 128
  imgsz_cpu: 128
  batch: 32
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 100
  init_weights: out/calyx_crops/run/weights/last.pt   # the shipped calyx model
  extra:
    mosaic: 0.0                  # a mosaic of four crops would shrink the calyx again
    scale: 0.2                   # the crop already fixes the apple's size
    close_mosaic: 0
    warmup_epochs: 1             # the weights are trained already: a short warm-up

export:
  opset: 17
  weights: last                  # the final epoch (no choice made on the monitoring crops)
