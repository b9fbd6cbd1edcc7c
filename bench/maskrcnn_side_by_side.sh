#!/bin/bash
# Issue 21's side by side, as run for docs/model-cards.md (Mask R-CNN on the shipped model's
# data): train, build the varied rendered test set, then every report beside YOLO's. From the
# repository root; about 2 hours on 2 CPU cores (the run there: --max-steps 400, stopped at
# step 251 and resumed with --max-steps 300). Not run by CI.
set -euxo pipefail
STEPS=${STEPS:-300}
.venv/bin/fruitloc train --backend maskrcnn --data src/fruitloc/train/maskrcnn_varieties.yaml \
    --out out/maskrcnn_var --device cpu --max-steps "$STEPS"
.venv/bin/python -c "from fruitloc.train._data import *; build_yolo_seg_dataset('out/synth_test_var', YoloSegDataConfig(synthetic_count=40, synthetic_seed=6000, lightings=('day', 'overcast', 'night', 'sun', 'backlight'), varieties=('red', 'bicolour', 'yellow', 'green'), camera_effects=True))"
M=maskrcnn:out/maskrcnn_var/model.pth
E=".venv/bin/fruitloc eval detect --format yolo --segmenter $M --input-scale 0.65"
V="--data out/synth_test_var/images/train --format yolo"
$E --data ../shared/data/applebbch81 --split val.txt --report bench/results/detect_applebbch81_maskrcnn
$E --data ../shared/data/applebbch76 --split val.txt --report bench/results/detect_applebbch76_maskrcnn
$E --data out/synth_test_var/images/train --report bench/results/detect_synthvar_maskrcnn
.venv/bin/fruitloc eval detect $V --segmenter yolo --report bench/results/detect_synthvar_yolo
.venv/bin/fruitloc eval detect $V --segmenter yolo --ap-conf 0.001 --report bench/results/detect_synthvar_yolo_ap
.venv/bin/fruitloc eval detect $V --segmenter color --report bench/results/detect_synthvar_color
.venv/bin/python bench/stereo.py --count 80 --segmenters color,yolo,yolo+refine,$M --points sphere \
    --maskrcnn-scale 0.4 --md bench/results/stereo_maskrcnn.md
$E --data out/synth_test_var/images/train --ap-conf 0.001 --report bench/results/detect_synthvar_maskrcnn_ap
$E --data ../shared/data/applebbch76 --split val.txt --ap-conf 0.001 --report bench/results/detect_applebbch76_maskrcnn_ap
$E --data ../shared/data/applebbch81 --split val.txt --ap-conf 0.001 --report bench/results/detect_applebbch81_maskrcnn_ap
