#!/usr/bin/env bash
# Installs what the project needs on a fresh machine (idempotent: a second run is a no-op): checks
# the Rust toolchain and creates the project venv (.venv) with libtorch for the trainer (PyTorch
# 2.15.0's, which tch 0.27 expects; .cargo/config.toml points the build at it).
#
#   scripts/setup.sh           the lean set (./run.sh): torch 2.15.0's wheel without its
#                              dependencies, and the two CUDA runtime libraries its libtorch_cpu
#                              links (cuda-toolkit[cudart,cupti], torch's own pin). The trainer
#                              builds (against .venv/libtorch: see the end) and runs with it (no
#                              GPU is used); Python's `import torch` does not work with it.
#   scripts/setup.sh --python  the lean set, then the rest of PyTorch's dependencies (the CUDA
#                              libraries, cuDNN, NCCL, triton, sympy, ...: what `import torch`
#                              needs, for Stable-Baselines3 and the PyTorch reference of
#                              `trainer bench`) and the Python client with its test extras
#                              (./test.sh). Added on top of the lean set; a venv that already has
#                              the full PyTorch is left as it is.
set -euo pipefail
cd "$(dirname "$0")/.."

# torch's pin of the CUDA toolkit (its Requires-Dist cuda-toolkit[...]==13.2.2): move both together.
TORCH=2.15.0
CUDA_TOOLKIT=13.2.2

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install Rust (rustup) first" >&2
  exit 1
fi
python_too=0
case "${1:-}" in
  "") ;;
  --python) python_too=1 ;;
  *) echo "setup: unknown argument $1 (usage: scripts/setup.sh [--python])" >&2; exit 2 ;;
esac

PY=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
pip() { .venv/bin/python -m pip "$@"; }
upgraded_pip=0
upgrade_pip() {
  if [[ $upgraded_pip == 0 ]]; then
    pip install --quiet --upgrade pip
    upgraded_pip=1
  fi
}

# The lean set, read from the installed distributions' metadata (nothing is imported).
lean=$(.venv/bin/python - "$TORCH" <<'EOF' 2>/dev/null || true
import sys
from importlib.metadata import PackageNotFoundError, version

try:
    ok = version("torch").split("+")[0] == sys.argv[1]
    ok = ok and bool(version("nvidia-cuda-runtime")) and bool(version("nvidia-cuda-cupti"))
except PackageNotFoundError:
    ok = False
print("yes" if ok else "no")
EOF
)
if [[ $lean != yes ]]; then
  echo "setup: installing libtorch into .venv (torch==$TORCH without dependencies, and cuda-toolkit[cudart,cupti]==$CUDA_TOOLKIT: 0.6 GB to download, 1.3 GB on disk)"
  upgrade_pip
  pip install --quiet "cuda-toolkit[cudart,cupti]==$CUDA_TOOLKIT"
  # Last, so that pip does not list the dependencies it leaves out as conflicts.
  pip install --quiet --no-deps "torch==$TORCH"
fi

if [[ $python_too == 1 ]]; then
  if ! .venv/bin/python -c 'import torch' >/dev/null 2>&1; then
    echo "setup: installing the rest of PyTorch $TORCH into .venv (what \`import torch\` needs: 2.6 GB to download, 4.7 GB more on disk)"
    upgrade_pip
    # torch is already there at this version: pip only adds its missing dependencies.
    pip install --quiet "torch==$TORCH"
  fi
  # Re-install only when the client's metadata changed since the last install.
  stamp=.venv/.uavdc-client-stamp
  want=$(sha256sum client-py/pyproject.toml | cut -d' ' -f1)
  if [[ ! -f $stamp || "$(cat "$stamp")" != "$want" ]]; then
    echo "setup: installing client-py with its test extras into .venv"
    upgrade_pip
    pip install --quiet -e "./client-py[test]"
    echo "$want" > "$stamp"
  fi
fi

# .venv/libtorch: a fixed path to libtorch for .cargo/config.toml, whatever the venv's Python
# version. With the whole of PyTorch's libraries it is the torch package itself. With the lean set
# it is a view of it without the CUDA half, since tch links libtorch_cuda.so wherever there is one,
# and libtorch.so (in the wheel a shim over libtorch_cpu.so and libtorch_cuda.so) always, and the
# linker then wants every library libtorch_cuda.so names (cuDNN, cuBLAS, NCCL, ...: what the lean
# set leaves out). The view holds include/ and lib/ with libtorch_cpu.so, libc10.so, libgomp.so.1,
# and libtorch.so standing for libtorch_cpu.so; it lies in site-packages beside torch/, so that
# libtorch_cpu.so's RPATH ($ORIGIN/../../nvidia/cu13/lib) finds the CUDA runtime from it too.
torch_dir=$(.venv/bin/python -c 'import importlib.util; print(importlib.util.find_spec("torch").submodule_search_locations[0])')
view=$(dirname "$torch_dir")/uavdc-libtorch
missing=0
if [[ -e $torch_dir/lib/libtorch_cuda.so ]]; then
  # (grep -c, not -q: with pipefail an early exit of grep can fail ldd with SIGPIPE.)
  missing=$(ldd "$torch_dir/lib/libtorch_cuda.so" | grep -c 'not found' || true)
fi
if [[ $missing -gt 0 ]]; then
  if [[ ! -e $view/lib/libtorch.so ]]; then
    rm -rf "$view"
    mkdir -p "$view/lib"
    ln -s ../torch/include "$view/include"
    for lib in libtorch_cpu.so libc10.so libgomp.so.1; do ln -s "../../torch/lib/$lib" "$view/lib/$lib"; done
    ln -s ../../torch/lib/libtorch_cpu.so "$view/lib/libtorch.so"
  fi
  # A build made against the whole of libtorch before (target/ kept, .venv made anew) has torch-sys
  # link libtorch_cuda.so, which the view has not: build torch-sys again.
  cleaned=" "
  for out in target/*/build/torch-sys-*/output; do
    if [[ ! -f $out ]] || ! grep -q 'rustc-link-lib=torch_cuda' "$out"; then continue; fi
    profile=${out#target/}
    profile=${profile%%/*}
    [[ $cleaned == *" $profile "* ]] && continue
    case $profile in
      debug) flags=() ;;
      release) flags=(--release) ;;
      *) flags=(--profile "$profile") ;;
    esac
    echo "setup: target/$profile was built against the whole of libtorch: cargo clean -p torch-sys ${flags[*]}"
    cargo clean -q -p torch-sys "${flags[@]}"
    cleaned+="$profile "
  done
  ln -sfn "$view" .venv/libtorch
else
  rm -rf "$view"
  ln -sfn "$torch_dir" .venv/libtorch
fi
