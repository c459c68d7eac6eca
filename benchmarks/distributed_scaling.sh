#!/usr/bin/env bash
# Data-parallel training on this machine (docs/distributed.md, docs/performance.md "Data-parallel training"): the
# same global batch trained by one process and by N ranks under mpirun, each process with one PoCL thread, side by
# side in one run. The single process uses --micro-batch B/N so that both compute the same thing (N micro-batches of
# B/N samples with their own BatchNorm statistics). Prints the median step time of each (the first step, which
# compiles the kernels, is left out), the all-reduce time per step, its bandwidth, the speedup and the efficiency.
#
# Usage: benchmarks/distributed_scaling.sh [--ranks N] [--crop HxW] [--batch B] [--steps S] [--bin PATH]
set -euo pipefail
ranks=2 crop=256x512 batch=2 steps=5 bin=build/bin/endodepth
while [ $# -gt 0 ]; do
  case "$1" in
    --ranks) ranks=$2; shift 2 ;;
    --crop) crop=$2; shift 2 ;;
    --batch) batch=$2; shift 2 ;;
    --steps) steps=$2; shift 2 ;;
    --bin) bin=$2; shift 2 ;;
    *) echo "distributed_scaling.sh: unknown argument $1" >&2; exit 1 ;;
  esac
done
command -v mpirun >/dev/null || { echo "distributed_scaling.sh: mpirun not found (tools/install-deps.sh)" >&2; exit 1; }
h=${crop%x*} w=${crop#*x}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
root=()
[ "$(id -u)" -eq 0 ] && root=(--allow-run-as-root)

"$bin" synth --out "$tmp/data" --count 8 --size "${w}x${h}" --seed 11 --quiet
args=(train --dataset synthetic --data "$tmp/data" --crop "$crop" --batch "$batch" --steps "$steps" --seed 2
      --no-augment --checkpoint-every 1000)
export POCL_MAX_PTHREAD_COUNT=1

# The median of log.csv's step_s over the steps after the first.
median_step() {
  awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "step_s") c = i; next }
           NR > 2 { print $c }' "$1" | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}

"$bin" "${args[@]}" --micro-batch $((batch / ranks)) --out "$tmp/one" > "$tmp/one.txt" 2>&1
mpirun "${root[@]}" --oversubscribe -x POCL_MAX_PTHREAD_COUNT -np "$ranks" "$bin" "${args[@]}" --out "$tmp/many" \
  > "$tmp/many.txt" 2>&1
t1=$(median_step "$tmp/one/log.csv")
tn=$(median_step "$tmp/many/log.csv")
line=$(grep "s of it reducing gradients" "$tmp/many.txt" | tail -1)
ar=$(sed -n 's/.*(\([0-9.]*\) s of it reducing gradients.*/\1/p' <<< "$line")
mpi=$(sed -n 's/.*: \([0-9.]*\) s in MPI_Allreduce.*/\1/p' <<< "$line")
wait=$(sed -n 's/.*, \([0-9.]*\) s waiting for the slowest rank.*/\1/p' <<< "$line")
ar=${ar:-nan} mpi=${mpi:-nan} wait=${wait:-nan}
awk -v t1="$t1" -v tn="$tn" -v ar="$ar" -v mpi="$mpi" -v wait="$wait" -v n="$ranks" -v crop="$crop" -v b="$batch" 'BEGIN {
  bytes = 4 * 2333347  # the gradient bucket: one float per parameter
  printf "{\"crop\": \"%s\", \"global_batch\": %d, \"ranks\": %d, \"threads_per_process\": 1,\n", crop, b, n
  printf " \"one_process_step_s\": %.3f, \"ranks_step_s\": %.3f,\n", t1, tn
  printf " \"reduce_s\": %.4f, \"mpi_allreduce_s\": %.4f, \"rank_wait_s\": %.4f, \"copies_s\": %.4f,\n", ar, mpi, wait, ar - mpi - wait
  printf " \"mpi_allreduce_GBps\": %.2f, \"speedup\": %.3f, \"efficiency\": %.3f}\n",
         (mpi > 0 ? 2 * (n - 1) / n * bytes / mpi / 1e9 : 0), t1 / tn, t1 / tn / n
}'
