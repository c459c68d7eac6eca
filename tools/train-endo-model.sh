#!/usr/bin/env bash
# The recipe behind models/sttr-light-endo.safetensors and models/specular-net.safetensors (docs/training.md,
# models/README.md): render the synthetic data, pre-train STTR-light on `things`, fine-tune it on `laparoscopy` with
# STTR's losses + 0.05 L_OP, fine-tune its best checkpoint once more on more pairs, export that run's best
# checkpoint (lowest validation MAE) as the weight file, train the specularity network on the laparoscopy pairs.
# About 2 hours on 2 AVX-512 CPU cores, 3.5 hours on 2 AVX2 ones (docs/training.md).
#
# Usage: tools/train-endo-model.sh WORK_DIR [ENDODEPTH_BINARY]
#
# Every stage is skipped when its output is complete and resumed when its run folder holds checkpoints, so an
# interrupted recipe continues where it stopped (bit-exact: docs/training.md, Resume). The seeds of the held-out
# test set (9001) are never used for training or validation.
set -euo pipefail

work=${1:?usage: tools/train-endo-model.sh WORK_DIR [ENDODEPTH_BINARY]}
bin=${2:-$(dirname "$0")/../build/bin/endodepth}
[ -x "$bin" ] || { echo "train-endo-model: $bin is not an executable endodepth" >&2; exit 1; }
bin=$(realpath "$bin")
mkdir -p "$work"
cd "$work"

synth() {  # synth OUT ARGS...: render unless OUT is complete (synth.json is written last)
  local out=$1
  shift
  if [ -f "$out/synth.json" ]; then echo "== $out: present"; return; fi
  rm -rf "$out"
  echo "== synth $out"
  "$bin" synth --out "$out" --size 320x256 --quiet "$@"
}

train() {  # train OUT ARGS...: train unless OUT/final.safetensors exists; resume from OUT's checkpoints
  local out=$1
  shift
  if [ -f "$out/final.safetensors" ]; then echo "== $out: trained"; return; fi
  echo "== train $out"
  if compgen -G "$out/ckpt_*.safetensors" > /dev/null; then
    "$bin" train --resume "$out" "$@"
  else
    rm -rf "$out"
    "$bin" train --out "$out" "$@"
  fi
}

# 1. data: pre-training scenes, laparoscopic validation scenes, the held-out test scenes
synth things_train --kind things --count 1500 --seed 1001
synth lap_val --kind laparoscopy --count 16 --seed 3001
synth lap_test --kind laparoscopy --count 60 --seed 9001

# 2. pre-training on things: the official rates (lr 1e-4, backbone 1e-4, regression head 2e-4), STTR's losses only
common=(--dataset synthetic --crop 128x256 --val lap_val --val-max 16 --checkpoint-every 100 --log-every 10)
train pretrain "${common[@]}" --data things_train --steps 1200 --lr 1e-4 --lr-backbone 1e-4 \
  --lr-regression 2e-4 --op-weight 0 --val-every 400 --seed 1

# 3. the laparoscopic training scenes; fine-tuning on them with STTR's losses + 0.05 L_OP, the learning rate
#    halved after every epoch (800 steps), validated every 200 steps; the checkpoint with the lowest validation
#    MAE (best.safetensors) becomes the weight file
synth lap_train --kind laparoscopy --count 800 --seed 2001
train finetune "${common[@]}" --data lap_train --init pretrain/final.safetensors --steps 3200 --lr 1e-4 \
  --lr-backbone 1e-4 --lr-regression 2e-4 --lr-decay 0.5 --op-weight 0.05 --val-every 200 --seed 2 \
  --attention-probs keep

# 4. a second fine-tuning from that checkpoint on twice the laparoscopic pairs (the first 800 are lap_train's), the
#    learning rate restarted at a quarter of the first one and halved after every epoch (1600 steps), validated at
#    full coverage (--val-fill, the test's protocol) on 64 other pairs every 400 steps; its best checkpoint becomes
#    the weight file
synth lap_train1600 --kind laparoscopy --count 1600 --seed 2001
synth lap_val64 --kind laparoscopy --count 64 --seed 3002
train refine --dataset synthetic --crop 128x256 --val lap_val64 --val-max 64 --val-fill --checkpoint-every 100 \
  --log-every 10 --data lap_train1600 --init finetune/best.safetensors --steps 2400 --lr 2.5e-5 \
  --lr-backbone 2.5e-5 --lr-regression 5e-5 --lr-decay 0.5 --op-weight 0.05 --val-every 400 --seed 3 \
  --attention-probs keep
[ -f refine/sttr-light-endo.safetensors ] ||
  "$bin" export-weights --in refine/best.safetensors --out refine/sttr-light-endo.safetensors

# 5. the specularity network on the laparoscopy pairs (clean images and highlight masks come with them)
if [ -f specular/weights.safetensors ]; then
  echo "== specular: trained"
elif compgen -G "specular/ckpt_*.safetensors" > /dev/null; then
  "$bin" despecular-train --data lap_train --resume specular --steps 3000 --batch 4 --crop 128x128 --seed 1 \
    --log-every 100
else
  "$bin" despecular-train --data lap_train --out specular --steps 3000 --batch 4 --crop 128x128 --seed 1 \
    --log-every 100
fi

echo "== done: $work/refine/sttr-light-endo.safetensors (STTR-light), $work/specular/weights.safetensors (specularity)"
