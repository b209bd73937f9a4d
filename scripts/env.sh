# Sourced by the other scripts: the project-local LibTorch (PyTorch 2.13.0 from PyPI) and the build
# environment that tch needs. Idempotent: installs only what is missing, then only checks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
TORCH_VERSION="2.13.0"
PY="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PY" -m venv "$VENV"
  "$VENV/bin/pip" install -q --upgrade pip
fi
# The torch Python module itself may not import on the lean set (it wants cuDNN); only its libraries
# and headers are used, so the installed version is read from the package metadata.
torch_dir() { "$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"] + "/torch")'; }
installed_torch() { "$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("torch"))' 2>/dev/null || true; }
if [ "$(installed_torch)" != "$TORCH_VERSION" ]; then
  if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi >/dev/null 2>&1; then
    echo "[setup] NVIDIA driver found: installing torch==$TORCH_VERSION with the full CUDA set"
    "$VENV/bin/pip" install -q "torch==$TORCH_VERSION"
  else
    # libtorch_cpu links libcudart and libcupti; nothing else of CUDA is needed without a GPU.
    echo "[setup] no NVIDIA driver: installing the lean CPU set of torch==$TORCH_VERSION"
    "$VENV/bin/pip" install -q --no-deps "torch==$TORCH_VERSION"
    "$VENV/bin/pip" install -q nvidia-cuda-runtime nvidia-cuda-cupti
  fi
fi
# Python tools used only by tests and dev scripts (independent DDS peer, bag writers, OpenCV SGBM,
# colcon with colcon-ros-cargo and cargo-ament-build for the ROS 2 package's build test).
if ! "$VENV/bin/python" -c "import numpy, cyclonedds, mcap, mcap_ros2, rosbags, cv2, PIL, colcon_core, colcon_ros_cargo" 2>/dev/null \
  || [ ! -x "$VENV/bin/cargo-ament-build" ]; then
  echo "[setup] installing the Python test tools"
  "$VENV/bin/pip" install -q -r "$ROOT/scripts/requirements-dev.txt"
fi

export VIRTUAL_ENV="$VENV"
export PATH="$VENV/bin:$PATH"
LIBTORCH="$(torch_dir)"
export LIBTORCH
export LIBTORCH_CXX11_ABI=1
export SSSMNET_TORCH_LIB="$LIBTORCH/lib"
# A CUDA torch must be force-linked (tch's libtorch_cuda is dropped under --as-needed).
if [ -e "$SSSMNET_TORCH_LIB/libtorch_cuda.so" ] && "$VENV/bin/python" -c "import importlib.metadata as m; m.version('nvidia-cudnn-cu13')" 2>/dev/null; then
  export SSSMNET_LINK_CUDA=1
else
  export SSSMNET_LINK_CUDA=0
fi
