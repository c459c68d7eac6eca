#!/usr/bin/env bash
# Benchmark-driven GEMM tuner: runs endodepth_bench's BM_TuneGemm (a 1024^3 product and the conv-shaped product
# M 64 x N 2*32768 x K 576) once per ENDODEPTH_GEMM candidate on the selected device, and prints GFLOP/s per
# candidate and the best by the geometric mean of the two shapes.
#
#   tools/tune_gemm.sh [path/to/endodepth_bench] [candidate ...]
#   ENDODEPTH_DEVICE=gpu tools/tune_gemm.sh build/bin/endodepth_bench local:8 local:16 local:32
#
# Default candidates: register tiles MR x NR x KU for CPUs plus the local-memory k-blocks for GPUs. The result goes
# into the per-device table kTable in runtime/gemm_tuning.cpp (see docs/performance.md, "Tuning"):
#   {"<part of the device name>", GemmConfig{"packed", MR, NR, KU, 16, D}},
set -euo pipefail
bench=${1:-build/bin/endodepth_bench}
shift || true
if [[ $# -gt 0 ]]; then
  candidates=("$@")
else
  candidates=(packed:8x32x4 packed:8x32x2 packed:8x32x8 packed:4x32x4 packed:6x32x4 packed:8x16x4 packed:12x16x4
              packed:4x64x4 packed:8x48x4 packed:8x32x4:d256 local:16 local:32)
fi
reps=${TUNE_REPETITIONS:-3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for c in "${candidates[@]}"; do
  if ! ENDODEPTH_GEMM="$c" "$bench" --benchmark_filter='^BM_TuneGemm' --benchmark_format=json \
      --benchmark_repetitions="$reps" --benchmark_report_aggregates_only=true >"$tmp/${c//[:x]/_}.json" \
      2>"$tmp/${c//[:x]/_}.err"; then
    echo "candidate $c failed:" >&2
    tail -5 "$tmp/${c//[:x]/_}.err" >&2
    rm -f "$tmp/${c//[:x]/_}.json"
  fi
done
python3 - "$tmp" "${candidates[@]}" <<'PY'
import json, math, os, sys
tmp, cands = sys.argv[1], sys.argv[2:]
rows = []
for c in cands:
    f = os.path.join(tmp, c.replace(":", "_").replace("x", "_") + ".json")
    if not os.path.exists(f):
        continue
    d = json.load(open(f))
    g = {}
    for b in d["benchmarks"]:
        if b.get("run_type") == "aggregate" and b.get("aggregate_name") != "median":
            continue
        g[b.get("run_name", b["name"])] = b["flops"] / 1e9
    vals = list(g.values())
    rows.append((math.exp(sum(map(math.log, vals)) / len(vals)), c, g))
if not rows:
    sys.exit("no candidate ran")
names = sorted(rows[0][2])
print("GFLOP/s (median) per candidate:")
print(f"  {'candidate':22s} " + " ".join(f"{n.split('/real_time')[0].replace('BM_TuneGemm/', ''):>36s}" for n in names) + f" {'geomean':>8s}")
for gm, c, g in sorted(rows, reverse=True):
    print(f"  {c:22s} " + " ".join(f"{g.get(n, float('nan')):36.1f}" for n in names) + f" {gm:8.1f}")
best = max(rows)
print(f"best: ENDODEPTH_GEMM={best[1]} ({best[0]:.1f} GFLOP/s geometric mean)")
PY
