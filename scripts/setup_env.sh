#!/usr/bin/env bash
# Create or reuse .venv, install torch (CPU build when none is installed), the package, and make
# sure SAPIEN finds a Vulkan device (installing Mesa's lavapipe software driver when it does not).
# Idempotent: a re-run with nothing changed only checks, in a few seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=${PYTHON:-python3}
STAMPS=.stamps
mkdir -p "$STAMPS"

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"

if ! "$VPY" -c "import torch" >/dev/null 2>&1; then
  echo "[setup] installing torch==2.13.0 (CPU build)"
  "$VPY" -m pip install -q torch==2.13.0
fi

want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
have=$(cat "$STAMPS/pip" 2>/dev/null || true)
if [ "$want" != "$have" ] || ! "$VPY" -c "import tac_maniskill, mani_skill" >/dev/null 2>&1; then
  echo "[setup] installing tac-maniskill and its dependencies"
  "$VPY" -m pip install -q -e ".[test]"
  echo "$want" > "$STAMPS/pip"
fi

vulkan_ok() {
  "$VPY" - <<'PY' >/dev/null 2>&1
import sapien
sapien.render.RenderSystem()
PY
}

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
  echo "[setup] need root to run: $*" >&2; return 1; fi; }

mesa_version() { dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^[0-9]+://; s/[^0-9.].*//'; }
version_ge() { [ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" = "$2" ]; }

if ! vulkan_ok; then
  echo "[setup] SAPIEN finds no Vulkan device: installing Mesa's lavapipe (needs Mesa >= 24.3)"
  if [ ! -r /etc/os-release ] || ! command -v apt-get >/dev/null; then
    echo "[setup] unsupported system: install a Vulkan driver (e.g. Mesa lavapipe >= 24.3, or a GPU driver) and re-run" >&2
    exit 1
  fi
  . /etc/os-release
  as_root apt-get update -qq
  if [ "${ID:-}" = debian ] && [ "${VERSION_CODENAME:-}" = bookworm ]; then
    # Debian 12's own Mesa (22.3) lacks VK_KHR_external_semaphore_fd; bookworm-backports has 25.x.
    # Use the mirror this machine's apt sources already use.
    uri=$(grep -hE '^URIs:' /etc/apt/sources.list.d/*.sources 2>/dev/null | grep -v security | head -n1 | awk '{print $2}')
    [ -n "$uri" ] || uri=$(grep -hE '^deb .* bookworm( |$)' /etc/apt/sources.list 2>/dev/null | head -n1 | awk '{print $2}')
    if [ -z "$uri" ]; then echo "[setup] could not find the apt mirror URI in /etc/apt/sources*" >&2; exit 1; fi
    if ! grep -rqs bookworm-backports /etc/apt/sources.list /etc/apt/sources.list.d/; then
      printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' "$uri" \
        | as_root tee /etc/apt/sources.list.d/bookworm-backports.sources >/dev/null
      as_root apt-get update -qq
    fi
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers >/dev/null
  else
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null
  fi
  v=$(mesa_version)
  if [ -z "$v" ] || ! version_ge "$v" 24.3; then
    echo "[setup] mesa-vulkan-drivers $v is older than 24.3: install a newer Mesa (or a GPU Vulkan driver) and re-run" >&2
    exit 1
  fi
  if ! vulkan_ok; then echo "[setup] Vulkan still unavailable after installing lavapipe" >&2; exit 1; fi
fi
echo "[setup] ready: $("$VPY" -c 'import torch, mani_skill, sapien; print("torch", torch.__version__, "| mani_skill", mani_skill.__version__, "| sapien", sapien.__version__)')"
