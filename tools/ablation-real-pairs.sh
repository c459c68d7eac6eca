#!/usr/bin/env bash
# Evaluates every run of an `endodepth ablation` study on the real pairs with ground truth, next to StereoSGBM, and
# writes real_pairs.md (per variant the mean and sample std over the seeds, and every run) beside ablation.md.
#
# Usage: tools/ablation-real-pairs.sh ABLATION_DIR [REAL_DATA_DIR]
#   ABLATION_DIR   the --out folder of `endodepth ablation` (its ablation.json names the variants and seeds)
#   REAL_DATA_DIR  the real fixtures (default: ../shared/data beside the checkout, or $ENDODEPTH_TEST_DATA)
# Environment: ENDODEPTH (the binary, default build/bin/endodepth).
#
# The pairs and settings are those of the shipped model's evaluation (tools/evaluate-endo-model.sh): Middlebury 2014
# Motorcycle at --scale 0.5, SCARED dataset_5 keyframe_1 rectified with its official calibration at --scale 0.25
# with depth <= 150 mm; both with --fill-occluded, SGBM with its invalid pixels filled by the same rule.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=tools/scared-ds5-folder.sh
. "$root/tools/scared-ds5-folder.sh"
abl=${1:?usage: tools/ablation-real-pairs.sh ABLATION_DIR [REAL_DATA_DIR]}
real=${2:-${ENDODEPTH_TEST_DATA:-$root/../shared/data}}
bin=${ENDODEPTH:-$root/build/bin/endodepth}
[ -d "$abl" ] || { echo "ablation-real-pairs: $abl is not a folder" >&2; exit 1; }
mb=$real/middlebury2014_motorcycle_Q_sttr
d5=$real/scared_ds5_kf1_toolkit
for d in "$mb" "$d5"; do [ -d "$d" ] || { echo "ablation-real-pairs: $d is missing" >&2; exit 1; }; done
out=$abl/real
mkdir -p "$out"

# SCARED dataset_5 keyframe_1 as a one-frame folder dataset (made once).
f=$out/ds5/folder
[ -f "$f/calib.json" ] || ds5Folder "$bin" "$d5" "$out/ds5"

ev() {  # ev OUT ARGS...: one evaluation, its metrics.json under OUT (kept when it is there)
  [ -f "$1/metrics.json" ] || "$bin" eval --quiet --save-frames 1 --out "$1" "${@:2}" > /dev/null
}
ev "$out/sgbm/mb" --dataset middlebury --data "$mb" --model sgbm
ev "$out/sgbm/ds5" --dataset folder --data "$f" --model sgbm --max-depth 150
# Every finished run (OUT/<variant>/seed<S>/ with several seeds, OUT/<variant>/ with one); runs evaluated before are
# kept, so the script can be run while the study goes on and again at its end.
for weights in "$abl"/*/seed*/final.safetensors "$abl"/*/final.safetensors; do
  [ -f "$weights" ] || continue
  d=$(dirname "$weights")
  case $d in */seed*) variant=$(basename "$(dirname "$d")") seed=${d##*/seed} ;; *) variant=$(basename "$d") seed=0 ;; esac
  [ "$variant" != pretrain ] || continue
  o=$out/$variant/seed$seed
  ev "$o/mb" --dataset middlebury --data "$mb" --weights "$weights" --scale 0.5 --fill-occluded
  ev "$o/ds5" --dataset folder --data "$f" --weights "$weights" --scale 0.25 --fill-occluded --max-depth 150
  echo "ablation-real-pairs: $variant seed $seed done" >&2
done
if [ ! -f "$abl/ablation.json" ]; then
  echo "ablation-real-pairs: no $abl/ablation.json yet (the study is still running): the table comes at its end" >&2
  exit 0
fi
init=$(python3 -c "import json, sys; print(json.load(open(sys.argv[1])).get('init') or '')" "$abl/ablation.json")
if [ -n "$init" ]; then  # the weights every run started from
  ev "$out/init/mb" --dataset middlebury --data "$mb" --weights "$init" --scale 0.5 --fill-occluded
  ev "$out/init/ds5" --dataset folder --data "$f" --weights "$init" --scale 0.25 --fill-occluded --max-depth 150
fi

python3 - "$abl" <<'PY'
import json, os, statistics, sys
abl = sys.argv[1]
out = os.path.join(abl, "real")
j = json.load(open(os.path.join(abl, "ablation.json")))
def m(path):
    a = json.load(open(os.path.join(path, "metrics.json")))["all"]
    return a["disparity"]["epe_px"], 100 * a["disparity"]["bad3"], a["depth"]["mae_mm"], a["depth"]["rmse_mm"]
def fmt(xs):
    return f"{statistics.mean(xs):.2f} ± {statistics.stdev(xs):.2f}" if len(xs) > 1 else f"{xs[0]:.2f}"
lines = ["# The ablation's runs on the real pairs", "",
         "Middlebury 2014 Motorcycle (741x497, `--scale 0.5 --fill-occluded`): EPE and 3-px error over the "
         "non-occluded GT pixels. SCARED dataset_5 keyframe_1 (1280x1024, official calibration, known to be wrong; "
         "`--scale 0.25 --fill-occluded`, depth <= 150 mm): depth MAE and RMSE against the toolkit depth. "
         "Mean ± sample std over the seeds; StereoSGBM with its invalid pixels filled.", "",
         "| model | seeds | Motorcycle EPE (px) | Motorcycle 3-px (%) | dataset_5 MAE (mm) | dataset_5 RMSE (mm) |",
         "|---|---:|---:|---:|---:|---:|"]
per_run = []
for v in j["variants"]:
    rows = []
    for r in v.get("runs", [v]):
        seed = r.get("seed", 0)
        d = os.path.join(out, v["variant"], f"seed{seed}")
        mb, d5 = m(os.path.join(d, "mb")), m(os.path.join(d, "ds5"))
        rows.append((mb[0], mb[1], d5[2], d5[3]))
        per_run.append(f"| {v['label']} | {seed} | {mb[0]:.2f} | {mb[1]:.1f} | {d5[2]:.2f} | {d5[3]:.2f} |")
    cols = list(zip(*rows))
    lines.append(f"| {v['label']} | {len(rows)} | " + " | ".join(fmt(list(c)) for c in cols) + " |")
if os.path.isdir(os.path.join(out, "init")):
    mb, d5 = m(os.path.join(out, "init", "mb")), m(os.path.join(out, "init", "ds5"))
    lines.append(f"| the initialisation | | {mb[0]:.2f} | {mb[1]:.1f} | {d5[2]:.2f} | {d5[3]:.2f} |")
mb, d5 = m(os.path.join(out, "sgbm", "mb")), m(os.path.join(out, "sgbm", "ds5"))
lines.append(f"| StereoSGBM | | {mb[0]:.2f} | {mb[1]:.1f} | {d5[2]:.2f} | {d5[3]:.2f} |")
lines += ["", "Every run:", "", "| model | seed | Motorcycle EPE (px) | Motorcycle 3-px (%) | dataset_5 MAE (mm) | "
          "dataset_5 RMSE (mm) |", "|---|---:|---:|---:|---:|---:|"] + per_run
open(os.path.join(out, "real_pairs.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
