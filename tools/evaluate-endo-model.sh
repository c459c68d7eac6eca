#!/usr/bin/env bash
# The evaluations of models/README.md and docs/models.md: the shipped STTR-light next to StereoSGBM (and, if given,
# another model such as the demo's) on the held-out laparoscopic scenes and on the real pairs with ground truth,
# pictures of a real pair without ground truth, the specularity network against the classical path, and the time
# and peak memory of full-resolution inference.
#
# Usage: tools/evaluate-endo-model.sh RECIPE_DIR OUT_DIR [REAL_DATA_DIR] [OTHER_WEIGHTS]
#   RECIPE_DIR     the folder of tools/train-endo-model.sh (its lap_test/ is the held-out test set, seed 9001)
#   REAL_DATA_DIR  the real fixtures (default: ../shared/data beside the checkout, or $ENDODEPTH_TEST_DATA)
#   OTHER_WEIGHTS  a second STTR-light to put in the tables (e.g. the demo's runs/demo/run/final.safetensors)
# Environment: ENDODEPTH (the binary, default build/bin/endodepth), SHIPPED (default models/sttr-light-endo.safetensors),
# SPECULAR (default models/specular-net.safetensors).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=tools/scared-ds5-folder.sh
. "$root/tools/scared-ds5-folder.sh"
recipe=${1:?usage: tools/evaluate-endo-model.sh RECIPE_DIR OUT_DIR [REAL_DATA_DIR] [OTHER_WEIGHTS]}
out=${2:?usage: tools/evaluate-endo-model.sh RECIPE_DIR OUT_DIR [REAL_DATA_DIR] [OTHER_WEIGHTS]}
real=${3:-${ENDODEPTH_TEST_DATA:-$root/../shared/data}}
other=${4:-}
bin=${ENDODEPTH:-$root/build/bin/endodepth}
shipped=${SHIPPED:-$root/models/sttr-light-endo.safetensors}
specular=${SPECULAR:-$root/models/specular-net.safetensors}
for f in "$bin" "$shipped" "$specular"; do [ -e "$f" ] || { echo "evaluate-endo-model: $f is missing" >&2; exit 1; }; done
[ -d "$recipe/lap_test" ] || { echo "evaluate-endo-model: $recipe/lap_test is missing" >&2; exit 1; }
mkdir -p "$out"

ev() { "$bin" eval --quiet --save-frames 3 "$@" | tee -a "$out/tables.txt"; }
timed() {  # timed NAME CMD...: wall time and peak resident memory of one command into $out/resources.txt
  local name=$1
  shift
  /usr/bin/time -f "$name %e s %M KB" -a -o "$out/resources.txt" "$@" > /dev/null
}
: > "$out/tables.txt"
: > "$out/resources.txt"

echo "== held-out laparoscopic scenes ($recipe/lap_test)"
ev --dataset synthetic --data "$recipe/lap_test" --weights "$shipped" --label shipped --out "$out/lap/shipped"
ev --dataset synthetic --data "$recipe/lap_test" --weights "$shipped" --fill-occluded --label shipped+fill \
  --out "$out/lap/shipped_fill"
ev --dataset synthetic --data "$recipe/lap_test" --model sgbm --label sgbm --out "$out/lap/sgbm"
if [ -n "$other" ]; then
  ev --dataset synthetic --data "$recipe/lap_test" --weights "$other" --label other --out "$out/lap/other"
  ev --dataset synthetic --data "$recipe/lap_test" --weights "$other" --fill-occluded --label other+fill \
    --out "$out/lap/other_fill"
fi

if [ -d "$real/middlebury2014_motorcycle_Q_sttr" ]; then
  echo "== Middlebury 2014 Motorcycle (quarter size, 741x497)"
  mb=$real/middlebury2014_motorcycle_Q_sttr
  ev --dataset middlebury --data "$mb" --weights "$shipped" --label "shipped" --out "$out/mb/shipped"
  for s in 1 0.5; do
    ev --dataset middlebury --data "$mb" --weights "$shipped" --scale $s --fill-occluded --label "shipped+fill@$s" \
      --out "$out/mb/shipped_fill_$s"
  done
  ev --dataset middlebury --data "$mb" --model sgbm --label sgbm --out "$out/mb/sgbm"
fi

if [ -d "$real/scared_ds5_kf1_toolkit" ]; then
  echo "== SCARED dataset_5 keyframe_1 (official calibration, known to be wrong), 1280x1024"
  d5=$real/scared_ds5_kf1_toolkit
  ds5Folder "$bin" "$d5" "$out/ds5"
  f=$out/ds5/folder
  ev --dataset folder --data "$f" --weights "$shipped" --scale 0.25 --max-depth 150 --label "shipped@0.25" \
    --out "$out/ds5/shipped_0.25"
  for s in 0.25 0.5 1; do
    ev --dataset folder --data "$f" --weights "$shipped" --scale $s --fill-occluded --max-depth 150 \
      --label "shipped+fill@$s" --out "$out/ds5/shipped_fill_$s"
  done
  ev --dataset folder --data "$f" --model sgbm --max-depth 150 --label sgbm --out "$out/ds5/sgbm"
fi

if [ -d "$real/scared_ds1_kf1_raw_and_rectified" ]; then
  echo "== SCARED dataset_1 keyframe_1 (no GT): pictures; time and memory at 1280x1024 and 640x480"
  d1=$real/scared_ds1_kf1_raw_and_rectified
  "$bin" rectify --calib "$d1/endoscope_calibration.yaml" --left "$d1/raw/Left_Image.png" \
    --right "$d1/raw/Right_Image.png" --out "$out/ds1/rectified" > "$out/ds1_rectify.txt"
  r=$out/ds1/rectified
  for s in 0.25 0.5 1; do
    timed "infer 1280x1024 scale $s" "$bin" infer --weights "$shipped" --left "$r/left.png" --right "$r/right.png" \
      --calib "$r/calib.json" --scale $s --fill-occluded --out "$out/ds1/shipped_$s"
  done
  "$bin" infer --model sgbm --left "$r/left.png" --right "$r/right.png" --calib "$r/calib.json" --out "$out/ds1/sgbm" \
    > /dev/null
  "$bin" rectify --calib "$d1/endoscope_calibration.yaml" --left "$d1/raw/Left_Image.png" \
    --right "$d1/raw/Right_Image.png" --size 640x480 --out "$out/ds1/rectified_640x480" > /dev/null
  r=$out/ds1/rectified_640x480
  for s in 0.5 1; do
    timed "infer 640x480 scale $s" "$bin" infer --weights "$shipped" --left "$r/left.png" \
      --right "$r/right.png" --calib "$r/calib.json" --scale $s --fill-occluded --out "$out/ds1/shipped_480_$s"
  done
  "$bin" infer --model sgbm --left "$r/left.png" --right "$r/right.png" --calib "$r/calib.json" \
    --out "$out/ds1/sgbm_480" > /dev/null
fi

echo "== specularity network against the classical path (held-out $recipe/lap_test)"
"$bin" despecular-train --data "$recipe/lap_test" --out "$out/specular" --eval "$specular" | tee "$out/specular.txt"

echo "== wrote $out/tables.txt, $out/resources.txt, $out/specular.txt and the frames under $out"
cat "$out/resources.txt"
