# fruitloc YOLO-seg recipe of the SHIPPED calyx stage: `fruitloc train --backend yolo --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# A second model that finds the calyx in a 128 px crop around each apple
# (fruitloc.segmentation._calyx.CalyxCropSegmenter): rendered apples only, since the real
# tiles' calyxes are not labelled. It starts from the shipped apple model's stage 2 (its
# features have seen real apples). Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; the starting weights were trained on applebbch81, which must be
# credited "AppleBBCH81, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes

data:
  real_root: null                # real tiles have no calyx labels
  synthetic_count: 600           # rendered 640 px scenes, one crop per apple -> train
  synthetic_val_count: 40        # more scenes' crops -> val (monitoring only)
  synthetic_seed: 0              # not seed 1000 (the red-only model's test views; docs/development.md)
  tile_px: 640
  crop_px: 128                   # crop side: the calyx is 30-40 px across there

train:
  epochs: 20
  imgsz: 128                     # the crop size, on a GPU too
  imgsz_cpu: 128
  batch: 32
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 100
  init_weights: out/yolo_s2/run/weights/last.pt   # the shipped apple model (stage 2)
  extra:
    mosaic: 0.0                  # a mosaic of four crops would shrink the calyx again
    scale: 0.2                   # the crop already fixes the apple's size
    close_mosaic: 0

export:
  opset: 17
  weights: last                  # the final epoch (no choice made on the monitoring crops)
