# fruitloc YOLO-seg recipe, stage 8 of yolo_varieties.yaml (every variety; CPU budget; trained
# and not shipped: docs/model-cards.md says why).
# `fruitloc train --backend yolo --data THIS_FILE --out DIR`. Run from the repository root,
# after yolo_varieties_stage6.yaml ran into out/yolo_var6: stage 5's data (out/yolo_var5_data)
# plus 400 new renders (out/yolo_var8_renders: seed 2000, no val split, the five lights, green
# apples in two views of five, camera effects), built with
#   build_yolo_seg_dataset("out/yolo_var8_renders", YoloSegDataConfig(synthetic_count=400,
#       synthetic_seed=2000, varieties=("green", "bicolour", "yellow", "green", "red"),
#       camera_effects=True))
# and a data.yaml (out/yolo_var8_data) whose train is the three image folders, val stage 4's.
# (Seed 2000 is also that of the calyx stage's development views: another run should take another.)
# From stage 6's last epoch, its rate on a new cosine to a tenth. Local weights only.
# Ultralytics is AGPL-3.0; credit "AppleBBCH81, LatHort / CC BY 4.0" and
# "AppleBBCH76, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes
data_yaml: out/yolo_var8_data/data.yaml   # stage 5's tiles and renders + 400 new renders

train:
  epochs: 3                      # 14-23 min an epoch at 416 px on the 2 cores, beside other work
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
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
    close_mosaic: 1              # mosaic off for the last epoch
    hsv_h: 0.1                   # hue jitter of +-36 degrees: red, orange, yellow, green skins
    hsv_s: 0.6
    hsv_v: 0.5                   # exposure: shade to sun
    scale: 0.5

export:
  opset: 17
  weights: last                  # the final epoch (the monitoring set holds val.txt tiles)
