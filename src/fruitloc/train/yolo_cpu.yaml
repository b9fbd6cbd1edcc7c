# fruitloc YOLO-seg recipe of the SHIPPED model (CPU budget): `fruitloc train --backend yolo --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# Trains FROM SCRATCH (an architecture yaml, no pretrained weights): nothing is downloaded.
# Ultralytics is AGPL-3.0; a model trained on applebbch81 must credit
# "AppleBBCH81, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes

data:
  real_root: ../shared/data/applebbch81   # train.txt -> train (pseudo-masks), val.txt -> val
  real_train_limit: null         # null: every train.txt tile
  real_val_limit: 100            # a fixed subset of val.txt, for monitoring only
  synthetic_count: 160           # synthetic left views (exact apple + calyx masks) -> train
  synthetic_val_count: 20        # more synthetic views -> val (calyx monitoring)
  synthetic_seed: 0
  tile_px: 640                   # synthetic views are rendered at the real tiles' size
  pseudo_mask_method: grabcut    # grabcut | colour | ellipse

train:
  epochs: 12                     # what fits in about an hour on 2 CPU cores
  imgsz: 640                     # on a GPU
  imgsz_cpu: 320                 # on the CPU: about 4-5 min an epoch on 2 cores
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30                   # early stop after this many epochs without val improvement
  extra: {}                      # any other Ultralytics train() argument, passed as it is

export:
  opset: 17                      # ONNX opset (onnxruntime >= 1.12 runs it)
