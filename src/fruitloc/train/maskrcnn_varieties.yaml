# fruitloc Mask R-CNN recipe on the shipped YOLO model's data (issue 21's side by side):
# `fruitloc train --backend maskrcnn --data THIS_FILE --out out/maskrcnn_var`, from the
# repository root, after the YOLO stages built out/yolo_var5_data (yolo_varieties_stage5.yaml's
# header). The same training images as the shipped model: AppleBBCH81 and AppleBBCH76 train
# tiles with pseudo-masks and the varied renders. From scratch: nothing is downloaded.
# On this machine's 2 cores an epoch is hours: run the same line again to resume (a checkpoint
# every 10 minutes); on a GPU add `--device 0` (640 px).
# Credit "AppleBBCH81, LatHort / CC BY 4.0" and "AppleBBCH76, LatHort / CC BY 4.0".
backend: maskrcnn

data_yaml: out/yolo_var5_data/data.yaml

train:
  epochs: 24
  batch: 4
  lr: 0.005                      # SGD, momentum 0.9; torchvision's 0.02 is for batch 16
  weight_decay: 0.0001
  warmup_iters: 200
  anchors: paper002              # paper 002's 16/64/128 px, 1:2 1:1 2:1
  backbone: resnet50-fpn         # or resnet-densenet (paper 002 s2.3.1)
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
  seed: 0
  workers: 2
  init_weights: null
