# fruitloc Mask R-CNN training recipe: `fruitloc train --backend maskrcnn --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# torchvision maskrcnn_resnet50_fpn (papers 000, 002), FROM SCRATCH unless init_weights names a
# local file (your own weights or torchvision's COCO file copied to disk): nothing is downloaded.
# A model trained on applebbch81 must credit "AppleBBCH81, LatHort / CC BY 4.0".
backend: maskrcnn

data:                            # the same dataset as the YOLO recipe (fruitloc.train._data)
  real_root: ../shared/data/applebbch81   # train.txt -> train (pseudo-masks), val.txt -> val
  real_train_limit: null
  real_val_limit: null
  synthetic_count: 400           # rendered views with exact apple + calyx masks -> train
  synthetic_val_count: 40
  synthetic_seed: 0
  tile_px: 640
  pseudo_mask_method: grabcut

train:
  epochs: 24
  max_steps: null                # or N: stop after N steps, the decay fitted to them
  batch: 4
  lr: 0.005                      # SGD, momentum 0.9; torchvision's 0.02 is for batch 16
  weight_decay: 0.0001
  warmup_iters: 200              # linear warm-up, then cosine decay to 0
  anchors: paper002              # paper 002's 16/64/128 px, 1:2 1:1 2:1 (or: default)
  backbone: resnet50-fpn         # torchvision's (or: resnet-densenet, paper 002 s2.3.1)
  imgsz: 640                     # short side on a GPU (the tiles are 640)
  imgsz_cpu: 416                 # on the CPU
  seed: 0
  workers: 2
  init_weights: null             # a local .pth: tensors with matching names and shapes are copied
