# fruitloc YOLO-seg recipe, stage 4 (CPU budget): `fruitloc train --backend yolo --data THIS_FILE --out DIR`.
# Relative paths resolve against the current directory (run from the repository root).
# Goes on from stage 3 (yolo_cpu_stage3.yaml, trained into out/yolo_s3) for 5 epochs at
# 416 px on stage 3's own dataset build, with mosaic off throughout (stage 3's monitoring mAP
# was still rising at its last epoch, with mosaic off for its last 3).
# Local weights only: nothing is downloaded.
# Ultralytics is AGPL-3.0; a model trained on applebbch81 must credit
# "AppleBBCH81, LatHort / CC BY 4.0".

model: yolo11n-seg.yaml          # Ultralytics architecture (ships with ultralytics), 2 classes
data_yaml: out/yolo_s3/dataset/data.yaml   # stage 3's dataset (LABELS_VERSION 2), as built

train:
  epochs: 5                      # about 35 minutes at 416 px on the 2 cores
  imgsz: 640                     # on a GPU
  imgsz_cpu: 416                 # on the CPU
  batch: 16
  seed: 0
  deterministic: true
  workers: 2                     # loader processes on a GPU (on the CPU Ultralytics loads in-process)
  patience: 30
  init_weights: out/yolo_s3/run/weights/last.pt   # stage 3 (a local file of an earlier run)
  extra:                         # any other Ultralytics train() argument, passed as it is
    close_mosaic: 5              # mosaic off for all 5 epochs
    warmup_epochs: 1             # the weights are trained already: a short warm-up

export:
  opset: 17                      # ONNX opset (onnxruntime >= 1.12 runs it)
  weights: last                  # the final epoch (the monitoring set holds val.txt tiles)
