#!/usr/bin/env bash
# Build TSID 1.10.0 from its PyPI source package against the INSTALLED pinocchio (PyPI `pin`),
# for the benchmark only (vsdemo/bench_tsid.py). The app never needs TSID.
#
#   bash benchmarks/build_tsid.sh          # idempotent: a no-op once built for this pinocchio
#   TSID_FORCE=1 bash benchmarks/build_tsid.sh   # rebuild from scratch
#   TSID_KEEP_BUILD=1 ...                        # keep sources, build tree and build deps
#   TSID_JOBS=1 ...                              # fewer parallel compile jobs (default 2)
#
# Why not `pip install tsid`: the PyPI wheel of tsid 1.10.0 was seen to crash (MemoryError /
# double free) with PyPI's pinocchio 4.x (C++ ABI mismatch between the binaries it was built
# against and the installed ones). Built from source against the installed pinocchio, it works.
#
# Everything goes under <repo>/build/ (to be git-ignored: `build/`), nothing into site-packages:
#   build/tsid-sdist/     tsid-1.10.0.tar.gz, from PyPI via pip             } removed after a
#   build/tsid-src/       its unpacked sources                              } successful build
#   build/tsid-deps/      build-only cmeel wheels (Eigen headers,           } (~120 MB) unless
#                         jrl-cmakemodules, urdfdom headers) + eiquadprog   } TSID_KEEP_BUILD=1
#   build/tsid-cmake/     the CMake build tree                              }
#   build/tsid-prefix/    what stays (~5 MB): lib/libtsid.so, lib/libeiquadprog.so (TSID's QP
#                         solver, copied from the eiquadprog wheel), lib/python3.X/site-packages/tsid
#   build/tsid-*.log      configure / build / install logs
# Build time on the project's shared 2-core machine, nice 19, 2 jobs: ~10 min.
#
# Network: PyPI only, through pip (the source package and four wheels, versions pinned below).
# Machine etiquette: everything heavy runs under `nice -n 19`, at most TSID_JOBS (default 2) jobs.
#
# DAQP: TSID 1.10.0 has NO DAQP backend (its solvers: eiquadprog, eiquadprog-fast, eiquadprog-rt,
# optionally proxqp / osqp / qpmad). DAQP support (SolverHQPDAQP, TSID_WITH_DAQP) was merged
# upstream after 1.10.0 (stack-of-tasks/tsid PR #326, July 2026), in no release up to 1.10.0, the
# newest on PyPI when this was written. It also needs DAQP's C library and CMake package, which
# the PyPI `daqp` wheel does not ship (only the Python extension). So: a TSID release > 1.10.0
# (or its devel sources, not on PyPI) + DAQP's C library built from its sources, then configure
# TSID with DAQP found (option name in that release's CMakeLists). vsdemo/bench_tsid.py times a
# tsid.Solver*DAQP* class automatically if the build has one.
set -euo pipefail

TSID_VERSION=1.10.0
# Build-only dependencies (the "[build]" extras of pin / eigenpy / tsid), pinned.
DEPS_WHEELS=(cmeel-eigen==3.4.1 jrl-cmakemodules==2.1.0 cmeel-urdfdom-headers==3.0.0 eiquadprog==1.3.2)

die() { echo "build_tsid.sh: error: $*" >&2; exit 1; }
say() { echo "build_tsid.sh: $*"; }

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="$REPO/build"
SRC="$BUILD/tsid-src"
DEPS="$BUILD/tsid-deps"
CMAKE_BUILD="$BUILD/tsid-cmake"
PREFIX="$BUILD/tsid-prefix"
STAMP="$PREFIX/.built"
JOBS="${TSID_JOBS:-2}"
PY="${PYTHON:-python3}"
NICE=(nice -n 19)

for tool in cmake make c++ "$PY"; do
    command -v "$tool" >/dev/null 2>&1 || die "'$tool' not found on PATH (needed to build TSID)"
done
PY="$(command -v "$PY")"
PY_EXE="$("$PY" -c 'import sys; print(sys.executable)')"  # the real interpreter, not a pyenv shim

# The installed pinocchio (its headers, CMake config and libraries come from the cmeel wheels).
PIN_INFO="$("$PY" - <<'EOF' 2>/dev/null
import os, sys
import pinocchio, eigenpy
prefix = os.path.abspath(os.path.join(os.path.dirname(pinocchio.__file__), *[".."] * 4))
ok = os.path.isfile(os.path.join(prefix, "lib", "cmake", "pinocchio", "pinocchioConfig.cmake"))
print(pinocchio.__version__, eigenpy.__version__, f"{sys.version_info[0]}.{sys.version_info[1]}", prefix if ok else "")
EOF
)" || die "python cannot import pinocchio and eigenpy: pip install -r requirements.txt first"
read -r PIN_VERSION EIGENPY_VERSION PY_MM CMEEL_PREFIX <<<"$PIN_INFO"
[ -n "${CMEEL_PREFIX:-}" ] || die "pinocchio $PIN_VERSION has no CMake config next to it (expected the PyPI 'pin' cmeel layout: <site-packages>/cmeel.prefix/lib/cmake/pinocchio)"
KEY="tsid $TSID_VERSION pinocchio $PIN_VERSION eigenpy $EIGENPY_VERSION python $PY_MM ($PY_EXE)"

PYLIB="$PREFIX/lib/python$PY_MM/site-packages"
DEPS_PREFIX="$DEPS/cmeel.prefix"
print_env() {
    echo
    echo "TSID $TSID_VERSION is in $PREFIX. To import it:"
    echo "  export PYTHONPATH=\"$PYLIB\${PYTHONPATH:+:\$PYTHONPATH}\""
    echo "  export LD_LIBRARY_PATH=\"$PREFIX/lib:$CMEEL_PREFIX/lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}\""
    echo "(the libraries also carry these paths as RUNPATH, so PYTHONPATH alone is enough;"
    echo " vsdemo/bench_tsid.py finds $PYLIB by itself)"
}
check_import() {
    # (TSID's bindings register one converter twice: a harmless RuntimeWarning, silenced here)
    PYTHONPATH="$PYLIB${PYTHONPATH:+:$PYTHONPATH}" "$PY" -W "ignore:to-Python converter:RuntimeWarning" -c \
        'import tsid, pinocchio; assert hasattr(tsid, "InverseDynamicsFormulationAccForce"); print("import tsid: ok,", tsid.__file__)'
}

if [ "${TSID_FORCE:-0}" != "1" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$KEY" ]; then
    if check_import; then
        say "already built ($KEY); TSID_FORCE=1 to rebuild"
        print_env
        exit 0
    fi
    say "a previous build exists but does not import: rebuilding"
fi
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" != "$KEY" ]; then
    say "previous build was for: $(cat "$STAMP")"
    say "now: $KEY -> rebuilding (TSID must match the installed pinocchio's ABI)"
fi
rm -rf "$SRC" "$CMAKE_BUILD" "$PREFIX"
mkdir -p "$BUILD" "$SRC"
T0=$SECONDS

# --- 1. the source package, from PyPI through pip --------------------------------------------
# `pip download --no-binary :all: tsid==1.10.0` does not work here: pip prepares the metadata of
# every source package it downloads, TSID's build backend (cmeel) has no metadata hook, so pip
# would run a whole TSID build just to read its name and version (and with :all: it first builds
# numpy, patchelf, ... from source, which fails). So pip is given a stub `cmeel` backend that only
# writes the metadata: pip fetches and hash-checks the sdist as usual, builds nothing.
SDIST_DIR="$BUILD/tsid-sdist"
SDIST="$SDIST_DIR/tsid-$TSID_VERSION.tar.gz"
if [ ! -f "$SDIST" ]; then
    say "downloading tsid-$TSID_VERSION.tar.gz from PyPI (pip)"
    STUB="$(mktemp -d)"
    trap 'rm -rf "$STUB"' EXIT
    mkdir -p "$STUB/cmeel"
    cat >"$STUB/cmeel/__init__.py" <<EOF
"""Stub PEP 517 backend: metadata only, so that 'pip download' fetches without building."""
import os


def get_requires_for_build_wheel(config_settings=None):
    return []


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    name = "tsid-$TSID_VERSION.dist-info"
    os.makedirs(os.path.join(metadata_directory, name), exist_ok=True)
    with open(os.path.join(metadata_directory, name, "METADATA"), "w") as f:
        f.write("Metadata-Version: 2.1\nName: tsid\nVersion: $TSID_VERSION\n")
    return name


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    raise RuntimeError("download-only stub backend (benchmarks/build_tsid.sh)")
EOF
    mkdir -p "$SDIST_DIR"
    PYTHONPATH="$STUB" "${NICE[@]}" "$PY" -m pip download --quiet --no-deps --no-build-isolation \
        --no-binary tsid "tsid==$TSID_VERSION" -d "$SDIST_DIR" \
        || die "pip could not download the tsid $TSID_VERSION source package from PyPI"
    [ -f "$SDIST" ] || die "pip did not save $SDIST"
fi
tar -xzf "$SDIST" -C "$SRC" --strip-components=1 || die "cannot unpack $SDIST"

# --- 2. build-only dependencies (wheels, PyPI, into build/tsid-deps) ----------------------------
# pinocchio's CMake config requires Eigen3 and urdfdom_headers, TSID's requires jrl-cmakemodules
# (the sdist has no cmake/ folder; without it TSID's CMakeLists would git-clone it) and eiquadprog.
if [ ! -f "$DEPS/.ok" ] || [ "$(cat "$DEPS/.ok")" != "${DEPS_WHEELS[*]}" ]; then
    say "installing build dependencies into $DEPS: ${DEPS_WHEELS[*]}"
    rm -rf "$DEPS"
    "${NICE[@]}" "$PY" -m pip install --quiet --no-deps --only-binary :all: --no-compile \
        --target "$DEPS" "${DEPS_WHEELS[@]}" \
        || die "pip could not install the build dependencies ${DEPS_WHEELS[*]}"
    echo "${DEPS_WHEELS[*]}" >"$DEPS/.ok"
fi

# --- 3. configure, build, install -------------------------------------------------------------
say "configuring (Release, Python bindings on, tests off) against pinocchio $PIN_VERSION in $CMEEL_PREFIX"
"${NICE[@]}" cmake -S "$SRC" -B "$CMAKE_BUILD" \
    -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_INSTALL_PREFIX="$PREFIX" \
    -DCMAKE_INSTALL_LIBDIR=lib \
    -DCMAKE_PREFIX_PATH="$DEPS_PREFIX;$CMEEL_PREFIX" \
    -DCMAKE_INSTALL_RPATH_USE_LINK_PATH=ON \
    -DPYTHON_EXECUTABLE="$PY_EXE" -DPython_EXECUTABLE="$PY_EXE" -DPython3_EXECUTABLE="$PY_EXE" \
    -DBUILD_PYTHON_INTERFACE=ON \
    -DBUILD_STANDALONE_PYTHON_INTERFACE=OFF \
    -DBUILD_TESTING=OFF \
    -DINSTALL_DOCUMENTATION=OFF \
    -DGENERATE_PYTHON_STUBS=OFF \
    -DCMAKE_VERBOSE_MAKEFILE=OFF \
    >"$BUILD/tsid-configure.log" 2>&1 \
    || { tail -n 40 "$BUILD/tsid-configure.log" >&2; die "CMake configure failed (full log: $BUILD/tsid-configure.log)"; }

say "building with $JOBS jobs under nice (log: $BUILD/tsid-build.log); expect ~10-11 min on 2 shared cores"
"${NICE[@]}" cmake --build "$CMAKE_BUILD" --parallel "$JOBS" >"$BUILD/tsid-build.log" 2>&1 \
    || { grep -n -m 20 -E "error|Error" "$BUILD/tsid-build.log" >&2 || true; die "build failed (full log: $BUILD/tsid-build.log)"; }
"${NICE[@]}" cmake --install "$CMAKE_BUILD" >"$BUILD/tsid-install.log" 2>&1 \
    || { tail -n 20 "$BUILD/tsid-install.log" >&2; die "install failed (log: $BUILD/tsid-install.log)"; }

[ -f "$PYLIB/tsid/__init__.py" ] || die "installed, but no $PYLIB/tsid/__init__.py (look in $PREFIX)"
# libtsid's RUNPATH starts with $ORIGIN: eiquadprog next to it, so build/tsid-deps can go.
cp -a "$DEPS_PREFIX"/lib/libeiquadprog.so* "$PREFIX/lib/" || die "cannot copy libeiquadprog.so into $PREFIX/lib"
if [ "${TSID_KEEP_BUILD:-0}" != "1" ]; then
    rm -rf "$SRC" "$CMAKE_BUILD" "$DEPS" "$SDIST_DIR"
fi
check_import || die "built and installed, but 'import tsid' fails (see the error above; TSID_FORCE=1 TSID_KEEP_BUILD=1 to rebuild and keep everything)"
echo "$KEY" >"$STAMP"
say "done in $((SECONDS - T0)) s"
print_env
