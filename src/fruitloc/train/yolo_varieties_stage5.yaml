# fruitloc YOLO-seg recipe, stage 5 of yolo_varieties.yaml (every variety; CPU budget).
# `fruitloc train --backend yolo --data THIS_FILE --out DIR`. Run from the repository root,
# after yolo_varieties_stage4.yaml ran into out/yolo_var4 (its dataset is stage 1's, rebuilt,
# and its init_from_onnx.pt is stage 3, then shipped, as a trainable checkpoint). The AppleBBCH76
# tiles (green apples, the weakest variety) are seen twice an epoch: out/yolo_var5_data holds
# a second link to each of them, made with
#   D=out/yolo_var5_data; S=$PWD/out/yolo_var4/dataset; mkdir -p $D/images/train $D/labels/train
#   for f in $(sed 's#images/##; s#\.jpg$##' ../shared/data/applebbch76/train.txt); do
#     ln -s $S/images/train/real_$f.jpg $D/images/train/dup_$f.jpg
#     ln -s $S/labels/train/real_$f.txt $D/labels/train/dup_$f.txt; done
# and a data.yaml whose train is [$S/images/train, $PWD/$D/images/train], val $S/images/val,
# names 0: apple, 1: calyx. (A `data:` section builds the same tiles today: stage 4's with
# `real_train_repeats: [1, 2]`.) A new cosine cycle from 0.6 of the rate stages 1-3 ran at.
# Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; credit "AppleBBCH81, LatHort / CC BY 4.0" and
# "AppleBBCH76, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes
data_yaml: out/yolo_var5_data/data.yaml   # out/yolo_var4/dataset + AppleBBCH76 train tiles again

train:
  epochs: 5                      # 12 min an epoch at 416 px on the 2 cores (16 on one)
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30
  init_weights: out/yolo_var4/init_from_onnx.pt   # stage 3 (shipped before this stage)
  extra:                         # any other Ultralytics train() argument, passed as it is
    optimizer: AdamW             # named, so that lr0 holds (auto would ignore it)
    lr0: 0.001                   # 0.6 of stages 1-3's 0.001667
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
