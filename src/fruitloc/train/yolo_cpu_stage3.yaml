# fruitloc YOLO-seg recipe of the SHIPPED model, stage 3 (CPU budget): `fruitloc train --backend yolo --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# Starts from stage 2 (yolo_cpu_stage2.yaml, trained into out/yolo_s2) and goes on at 416 px
# on labels whose real boxes are exact (LABELS_VERSION 2: pseudo-mask polygons stretched onto
# their labelled boxes; stages 1-2 learnt from boxes of IoU 0.76 with the labels).
# Local weights only: nothing is downloaded.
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
  epochs: 10                     # about an hour at 416 px on the 2 cores
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30                   # early stop after this many epochs without val improvement
  init_weights: out/yolo_s2/run/weights/last.pt    # stage 2 (a local file of an earlier run)
  extra:                         # any other Ultralytics train() argument, passed as it is
    close_mosaic: 3              # mosaic off for the last 3 epochs
    warmup_epochs: 1             # the weights are trained already: a short warm-up

export:
  opset: 17                      # ONNX opset (onnxruntime >= 1.12 runs it)
  weights: last                  # the final epoch: the monitoring set holds val.txt tiles, so
                                 # Ultralytics' best.pt would be a choice made on them
