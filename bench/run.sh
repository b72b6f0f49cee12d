#!/usr/bin/env bash
# Side-by-side comparison of Reprise with the established Python libraries, on the same files,
# measured in one run. Usage (from anywhere): bash bench/run.sh [--quick]
#   creates bench/.venv from bench/requirements.txt (once), writes bench/data with
#   `bench_data`, times ours (`bench_ours`) and the peers (`peers.py`), prints one table of
#   ratios and writes bench/out/{ours,peers,meta}.json, bench/out/table.md and
#   bench/out/perf_scaling.svg.
# Environment: CARGO_TARGET_DIR is honoured; BENCH_QUICK=1 (or --quick) takes fewer repetitions;
# BENCH_GMR_LARGE=1 adds gmr's EM at N = 64 000. OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE are left as
# the machine sets them and recorded in meta.json.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
cd "$root"
[[ "${1:-}" == "--quick" ]] && export BENCH_QUICK=1
py="${PYTHON:-python3}"
if [[ ! -x "$here/.venv/bin/python" ]]; then
  "$py" -m venv "$here/.venv"
  "$here/.venv/bin/pip" install -q --upgrade pip
fi
"$here/.venv/bin/pip" install -q -r "$here/requirements.txt"
# One thread for every peer (BLAS, OpenMP); peers.py adds a threadpoolctl limit of 1.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
data="$here/data"
out="$here/out"
mkdir -p "$out"
cargo build --release -q -p reprise-learn --example bench_data --example bench_ours
tdir="${CARGO_TARGET_DIR:-$root/target}"
"$tdir/release/examples/bench_data" "$data"
# Machine and load, recorded with the results.
model="$(lscpu | sed -n 's/^Model name: *//p')"
mhz="$(lscpu | sed -n 's/^BogoMIPS: *//p')"
fma512=0; grep -qw avx512f /proc/cpuinfo && fma512=1
"$here/.venv/bin/python" - "$out/meta.json" "$model" "$mhz" "$fma512" <<'PY'
import json, os, sys, subprocess
path, model, bogo, fma512 = sys.argv[1], sys.argv[2], float(sys.argv[3] or 0), sys.argv[4] == "1"
ghz = bogo / 2 / 1000  # BogoMIPS = 2 × clock on x86
# FP64 flops per cycle per core: 2 FMA ports × (8 lanes with AVX-512, else 4) × 2 flops.
per_cycle = 2 * (8 if fma512 else 4) * 2
json.dump({"cpu": model, "ghz": ghz, "peak_gflops": per_cycle * ghz,
           "peak_note": f"{ghz:.1f} GHz × {per_cycle} flop/cycle (2 FMA ports × {'AVX-512' if fma512 else 'AVX2'})",
           "uptime": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(),
           "env": {k: os.environ.get(k) for k in ["OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"]}},
          open(path, "w"), indent=1)
PY
echo "load before: $(uptime)" >&2
"$tdir/release/examples/bench_ours" "$data" > "$out/ours.json"
"$here/.venv/bin/python" "$here/peers.py" "$data" > "$out/peers.json"
echo "load after: $(uptime)" >&2
"$here/.venv/bin/python" "$here/report.py" "$out/ours.json" "$out/peers.json" "$out/meta.json" \
  "$out/perf_scaling.svg" | tee "$out/table.md"
