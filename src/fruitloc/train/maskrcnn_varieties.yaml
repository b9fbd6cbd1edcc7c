# fruitloc Mask R-CNN recipe on the shipped YOLO model's data (issue 21's side by side):
# `fruitloc train --backend maskrcnn --data THIS_FILE --out out/maskrcnn_var`, from the
# repository root. The same training tiles as the shipped model (yolo_varieties_stage5.yaml):
# AppleBBCH81 and AppleBBCH76 train tiles with pseudo-masks (the AppleBBCH76 ones twice an
# epoch) and the varied renders. From scratch: nothing is downloaded.
# On this machine's 2 cores an epoch is hours: add `--max-steps N` for a run that fits (the
# decay is fitted to N), or run the same line again to resume (a checkpoint every 10 minutes);
# on a GPU add `--device 0` (640 px).
# Credit "AppleBBCH81, LatHort / CC BY 4.0" and "AppleBBCH76, LatHort / CC BY 4.0".
backend: maskrcnn

data:                            # yolo_varieties_stage4.yaml's, AppleBBCH76 repeated as stage 5
  real_root: ../shared/data/applebbch81      # ripe red apples: train.txt -> train
  more_real_roots: [../shared/data/applebbch76]   # green apples among green leaves
  real_train_limit: null
  real_val_limit: 60
  real_train_repeats: [1, 2]
  synthetic_count: 400           # renders: 5 lights x 4 varieties, cycled
  synthetic_val_count: 20
  synthetic_seed: 1000
  tile_px: 640
  pseudo_mask_method: grabcut
  lightings: [day, overcast, night, sun, backlight]
  varieties: [red, bicolour, yellow, green]
  camera_effects: true

train:
  epochs: 24
  max_steps: null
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
