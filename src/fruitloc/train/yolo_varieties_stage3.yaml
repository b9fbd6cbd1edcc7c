# fruitloc YOLO-seg recipe, stage 3 of yolo_varieties.yaml (every variety; CPU budget):
# `fruitloc train --backend yolo --data THIS_FILE --out DIR`. Run from the repository root,
# after yolo_varieties_stage2.yaml ran into out/yolo_var2: its dataset as built, going on from
# its last epoch with the learning rate decaying to a tenth on a cosine, no warm-up (stages 1
# and 2: a linear decay to a hundredth). Its lr0 never applied: `optimizer: auto` ran AdamW
# at 0.001667, as in stages 1-2.
# Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; credit "AppleBBCH81, LatHort / CC BY 4.0" and
# "AppleBBCH76, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes
data_yaml: out/yolo_var2/dataset/data.yaml   # stage 2's dataset, as built

train:
  epochs: 5                      # 12-14 min an epoch at 416 px on the 2 cores
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30
  init_weights: out/yolo_var2/run/weights/last.pt   # stage 2's final epoch
  extra:                         # any other Ultralytics train() argument, passed as it is
    lr0: 0.002                   # ignored (optimizer: auto, above); kept as it ran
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
