# fruitloc YOLO-seg recipe, stage 2 of yolo_varieties.yaml (every variety; CPU budget):
# `fruitloc train --backend yolo --data THIS_FILE --out DIR`. Run from the repository root,
# after yolo_varieties.yaml ran into out/yolo_var: the same data, goes on from its last epoch
# (a warm restart of the learning-rate schedule). Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; credit "AppleBBCH81, LatHort / CC BY 4.0" and
# "AppleBBCH76, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes

data:
  real_root: ../shared/data/applebbch81      # ripe red apples: train.txt -> train
  more_real_roots: [../shared/data/applebbch76]   # green apples among green leaves
  real_train_limit: null         # null: every train.txt tile
  real_val_limit: 60             # a fixed subset of each val.txt, for monitoring only
  synthetic_count: 400           # renders: 5 lights x 4 varieties, cycled
  synthetic_val_count: 20
  synthetic_seed: 1000           # other scenes than the earlier stages' (seed 0)
  tile_px: 640
  pseudo_mask_method: grabcut
  lightings: [day, overcast, night, sun, backlight]
  varieties: [red, bicolour, yellow, green]
  camera_effects: true

train:
  epochs: 6                      # 12-14 min an epoch at 416 px on the 2 cores
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30
  init_weights: out/yolo_var/run/weights/last.pt   # stage 1's final epoch
  extra:                         # any other Ultralytics train() argument, passed as it is
    close_mosaic: 2              # mosaic off for the last 2 epochs
    warmup_epochs: 1             # the weights are trained already: a short warm-up
    hsv_h: 0.1                   # hue jitter of +-36 degrees: red, orange, yellow, green skins
    hsv_s: 0.6
    hsv_v: 0.5                   # exposure: shade to sun
    scale: 0.5

export:
  opset: 17
  weights: last                  # the final epoch (the monitoring set holds val.txt tiles)
