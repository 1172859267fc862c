#!/usr/bin/env bash
# Build the ROS 2 interface packages msg_schemas/tf2_msgs (tf2_msgs/TFMessage, which no pip wheel
# provides; skipped when the venv already has a tf2_msgs that is not this build) and msg_schemas/
# (wfs_msgs) with only the pip-installed ROS 2 Jazzy wheels of a venv, and install them into that
# venv's prefix:
#   <venv>/share/wfs_msgs, <venv>/lib/libwfs_msgs__*.so, <venv>/include/wfs_msgs,
#   <venv>/lib/pythonX.Y/site-packages/wfs_msgs   (import wfs_msgs.msg / wfs_msgs.srv)
# and the same for tf2_msgs, so that AMENT_PREFIX_PATH=<venv> finds them.
#
# usage: scripts/build_msgs.sh VENV_DIR [BUILD_DIR]
#   BUILD_DIR (of wfs_msgs) defaults to <repo>/build/wfs_msgs; tf2_msgs builds beside it, in
#   BUILD_DIR/../tf2_msgs.  Re-running is incremental (a no-op when nothing changed).  Needs a C/C++ compiler and the Python headers (Python.h) of the venv's interpreter.
#   env: WFS_MSGS_CLEAN=1 wipes BUILD_DIR first.
set -euo pipefail

log() { printf '[build_msgs] %s\n' "$*"; }
die() { printf '[build_msgs] ERROR: %s\n' "$*" >&2; exit 1; }

[ $# -ge 1 ] && [ $# -le 2 ] || die "usage: $0 VENV_DIR [BUILD_DIR]"

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SRC="$REPO/msg_schemas"
[ -d "$1" ] || die "venv '$1' does not exist (create it with scripts/setup_env.sh)"
VENV="$(cd "$1" && pwd)"
BUILD="${2:-$REPO/build/wfs_msgs}"
mkdir -p "$BUILD"
BUILD="$(cd "$BUILD" && pwd)"

PY="$VENV/bin/python"
CMAKE="$VENV/bin/cmake"
NINJA="$VENV/bin/ninja"
for exe in "$PY" "$CMAKE" "$NINJA"; do
  [ -x "$exe" ] || die "$exe not found: pip install -r requirements.txt into $VENV first"
done
[ -f "$VENV/share/rosidl_default_generators/cmake/rosidl_default_generators-config.cmake" ] ||
  [ -f "$VENV/share/rosidl_default_generators/cmake/rosidl_default_generatorsConfig.cmake" ] ||
  die "rosidl_default_generators is not installed in $VENV (pip install -r requirements.txt)"

# The venv's python re-executes itself once with LD_LIBRARY_PATH set (ros_wheels_bootstrapper);
# that is harmless here.
read -r PY_INC NP_INC PY_SITE < <("$PY" - <<'EOF'
import sysconfig, numpy
print(sysconfig.get_paths()["include"], numpy.get_include(), sysconfig.get_paths()["platlib"])
EOF
) || die "could not query $PY (is numpy installed?)"
[ -f "$PY_INC/Python.h" ] ||
  die "Python.h not found in $PY_INC: install the Python development headers (e.g. python3.11-dev)"
command -v "${CXX:-g++}" >/dev/null 2>&1 || command -v c++ >/dev/null 2>&1 ||
  die "no C++ compiler found (install g++)"

# --- 1. fix the build-machine paths baked into the wheels' CMake export files -----------------
# The *_rosidl_generator_pyExport.cmake files of the message wheels (std_msgs, geometry_msgs,
# builtin_interfaces, ...) declare INTERFACE_INCLUDE_DIRECTORIES of the wheel build machine
# (/opt/python/cp311-cp311/...), which CMake rejects as non-existent paths of an imported target.
# Rewrite them (once; idempotent: a fixed file no longer matches) to this venv's Python and numpy
# include directories.
mapfile -t BAD < <(grep -rlE '/opt/python/cp3[0-9]+-cp3[0-9]+' "$VENV/share" --include='*.cmake' 2>/dev/null || true)
if [ "${#BAD[@]}" -gt 0 ]; then
  log "rewriting the wheel build-machine paths in ${#BAD[@]} CMake files of $VENV/share"
  log "  Python include -> $PY_INC"
  log "  numpy include  -> $NP_INC"
  sed -i -E \
    -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/lib/python3\.[0-9]+/site-packages/numpy/_core/include#${NP_INC}#g" \
    -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/include/python3\.[0-9]+#${PY_INC}#g" \
    "${BAD[@]}"
  if grep -lE '/opt/python/cp3[0-9]+-cp3[0-9]+' "${BAD[@]}" >/dev/null 2>&1; then
    die "unexpected /opt/python paths left in: $(grep -lE '/opt/python/cp3' "${BAD[@]}" | tr '\n' ' ')"
  fi
fi

# --- 2. configure (only when needed), build, install ------------------------------------------
export PATH="$VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export PYTHONDONTWRITEBYTECODE=1

if [ "${WFS_MSGS_CLEAN:-0}" = 1 ]; then
  log "WFS_MSGS_CLEAN=1: removing $BUILD"
  rm -rf "$BUILD"; mkdir -p "$BUILD"
fi

# build_pkg SRC BUILD: configure (only when needed), build and install one interface package
build_pkg() {
  local src="$1" build="$2" name need_configure=1 t0 n_new
  name="$(basename "$build")"
  mkdir -p "$build"
  if [ -f "$build/build.ninja" ] && [ -f "$build/CMakeCache.txt" ] &&
     grep -qxF "CMAKE_INSTALL_PREFIX:PATH=$VENV" "$build/CMakeCache.txt" &&
     grep -qxF "CMAKE_HOME_DIRECTORY:INTERNAL=$src" "$build/CMakeCache.txt"; then
    need_configure=0
  elif [ -f "$build/CMakeCache.txt" ]; then
    log "build dir $build is incomplete or was configured for another venv/source: starting it afresh"
    rm -rf "$build"; mkdir -p "$build"
  fi

  t0=$(date +%s)
  if [ "$need_configure" = 1 ]; then
    log "configuring $src -> $build (install prefix $VENV)"
    "$CMAKE" -S "$src" -B "$build" -G Ninja \
      -DCMAKE_MAKE_PROGRAM="$NINJA" \
      -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_INSTALL_PREFIX="$VENV" \
      -DCMAKE_PREFIX_PATH="$VENV" \
      -DBUILD_TESTING=OFF \
      -DPython3_EXECUTABLE="$PY" \
      -DPython3_FIND_VIRTUALENV=ONLY \
      -DPython3_INCLUDE_DIR="$PY_INC" \
      -DPython3_NumPy_INCLUDE_DIR="$NP_INC" \
      -DPYTHON_INSTALL_DIR="${PY_SITE#"$VENV"/}" \
      -DPYTHON_EXECUTABLE="$PY" \
      > "$build/configure.log" 2>&1 || { tail -n 40 "$build/configure.log" >&2; die "cmake configure of $name failed (full log: $build/configure.log)"; }
  fi

  log "building $name (ninja)"
  "$CMAKE" --build "$build" > "$build/build.log" 2>&1 ||
    { tail -n 40 "$build/build.log" >&2; die "build of $name failed (full log: $build/build.log)"; }
  "$CMAKE" --install "$build" > "$build/install.log" 2>&1 ||
    { tail -n 40 "$build/install.log" >&2; die "install of $name failed (full log: $build/install.log)"; }
  n_new=$(grep -c '^-- Installing' "$build/install.log" || true)
  log "installed $name into $VENV ($n_new files updated) in $(( $(date +%s) - t0 )) s"
}

# tf2_msgs first (a ROS install or a wheel that has it wins: then ours is not built)
TF2_BUILD="$(dirname "$BUILD")/tf2_msgs"
if [ -f "$VENV/share/tf2_msgs/package.xml" ] && [ ! -f "$TF2_BUILD/install_manifest.txt" ]; then
  log "tf2_msgs is already installed in $VENV (not by this script): not building msg_schemas/tf2_msgs"
else
  build_pkg "$SRC/tf2_msgs" "$TF2_BUILD"
fi
build_pkg "$SRC" "$BUILD"

# --- 3. check the result from the venv's python -----------------------------------------------
AMENT_PREFIX_PATH="$VENV" "$PY" - <<'EOF' || die "wfs_msgs or tf2_msgs was installed but does not import/load"
from rclpy.serialization import serialize_message, deserialize_message
from wfs_msgs.msg import WrenchFeasibleSet
from wfs_msgs.srv import MaxForce
m = WrenchFeasibleSet(status=WrenchFeasibleSet.STATUS_INPUT_CLAMPED, capacities=[1.5])
m2 = deserialize_message(serialize_message(m), WrenchFeasibleSet)  # loads the C type support
assert m2.status == 5 and list(m2.capacities) == [1.5], m2
MaxForce.Request(); MaxForce.Response()
from geometry_msgs.msg import TransformStamped
from tf2_msgs.msg import TFMessage
t = TFMessage(transforms=[TransformStamped(child_frame_id="h")])
assert deserialize_message(serialize_message(t), TFMessage).transforms[0].child_frame_id == "h"
import wfs_msgs
print("[build_msgs] ok: import wfs_msgs.msg, wfs_msgs.srv, tf2_msgs.msg from", wfs_msgs.__path__[0])
EOF
