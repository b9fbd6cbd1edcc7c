# fruitloc YOLO-seg recipe, stage 7 of yolo_varieties.yaml (every variety; CPU budget; trained
# and not shipped: docs/model-cards.md says why).
# `fruitloc train --backend yolo --data THIS_FILE --out DIR`. Run from the repository root,
# after yolo_varieties_stage6.yaml ran into out/yolo_var6: the same data (out/yolo_var5_data,
# made by the commands in stage 5's header), from stage 6's last epoch, at 512 px instead of
# 416 (stage 6 at 416 no longer moved the real AP; apples of a 640 px tile are 30-90 px).
# Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; credit "AppleBBCH81, LatHort / CC BY 4.0" and
# "AppleBBCH76, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes
data_yaml: out/yolo_var5_data/data.yaml   # out/yolo_var4/dataset + AppleBBCH76 train tiles again

train:
  epochs: 4                      # about 1.5x stage 6's 14-17 min an epoch (512 px), 2 cores
  imgsz: 640                     # on a GPU
  imgsz_cpu: 512                 # on the CPU
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30
  init_weights: out/yolo_var6/run/weights/last.pt   # stage 6 (shipped), its last epoch
  extra:                         # any other Ultralytics train() argument, passed as it is
    optimizer: AdamW             # named, so that lr0 holds (auto would ignore it)
    lr0: 0.0005                  # stage 6's
    lrf: 0.1
    cos_lr: true
    warmup_epochs: 0             # the weights are trained already
    close_mosaic: 2              # mosaic off for the last 2 epochs
    hsv_h: 0.1                   # hue jitter of +-36 degrees: red, orange, yellow, green skins
    hsv_s: 0.6
    hsv_v: 0.5                   # exposure: shade to sun
    scale: 0.5

export:
  opset: 17
  weights: last                  # the final epoch (the monitoring set holds val.txt tiles)
