#!/usr/bin/env bash
# Installs the real Depth Anything 3 package (PyPI depth-anything-3, model code without weights)
# into the project's venv, for the DA3 route's test against the real model
# (tests/python/test_da3_real.py) and its timing. Its own requirements pin xformers and numpy<2,
# which would replace the torch and numpy g3ar is built against, so the package is installed
# without them and only what building and running the model imports is added, with the
# installed torch held fixed. Run scripts/setup.sh first.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${G3AR_VENV:-$root/.venv}"
py="$venv/bin/python"
stamp="$venv/.g3ar-da3"
version="0.1.1"
if [[ -f "$stamp" && "$(cat "$stamp")" == "$version" ]]; then
  echo "setup_da3: ready (depth-anything-3 $version)"
  exit 0
fi
torch_version="$("$py" -c 'import torch; print(torch.__version__.split("+")[0])')"
constraints="$(mktemp)"
trap 'rm -f "$constraints"' EXIT
echo "torch==$torch_version" > "$constraints"
echo "setup_da3: installing depth-anything-3 $version (torch $torch_version kept)"
"$py" -m pip install -q --no-deps "depth-anything-3==$version"
"$py" -m pip install -q -c "$constraints" addict einops evo huggingface-hub imageio "moviepy==1.0.3" \
  omegaconf opencv-python-headless pillow plyfile pycolmap safetensors torchvision trimesh matplotlib pyyaml tqdm
printf '%s' "$version" > "$stamp"
echo "setup_da3: ready (depth-anything-3 $version)"
