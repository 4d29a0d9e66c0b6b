#!/usr/bin/env bash
# Build the device-like interpreter (boards/micropython/README.md):
#
#   boards/micropython/build.sh [OUT]            (`make device`; OUT defaults to build/micropython)
#
#   OUT/micropython          MicroPython v1.25.0 unix port, variant adcs32 (32-bit, REPR_C,
#                            float32, ulab 6.5.3 as CircuitPython configures it)
#   OUT/micropython-frozen   the same with the flight code frozen in (variant adcs32f, exactly
#                            what `python -m ground.firmware_stage` stages)
#   OUT/mpy-cross            the same version's mpy-cross
#
# Sources: ../shared/vendor/*.tar.xz (or $ADCS_SHARED_DIR/vendor) when present, else a git
# clone of the public repositories at the same commits.  Installs Debian's gcc-multilib with
# apt-get when `gcc -m32` cannot link.  Incremental: a second run rebuilds nothing.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
OUT=${1:-$REPO/build/micropython}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
PYTHON=${PYTHON:-python3}
JOBS=${JOBS:-$(nproc 2>/dev/null || echo 2)}

MP_TAG=v1.25.0
MP_COMMIT=f498a16c7db6          # MicroPython v1.25.0, the core of CircuitPython 10.0/10.1
ULAB_COMMIT=1d3ddd8f5228        # ulab 6.5.3, the version CircuitPython 9.2-10 ships
MP_TAR=micropython-v1.25.0-subset.tar.xz
ULAB_TAR=ulab-6.5.3-1d3ddd8.tar.xz
SHARED=${ADCS_SHARED_DIR:-$REPO/../shared}
SRC=$OUT/src                    # the MicroPython tree
ULAB=$OUT/ulab                  # holds code/micropython.mk (USER_C_MODULES)

log() { echo "build.sh: $*" >&2; }

# ---- sources ---------------------------------------------------------------------------------
unpack() {  # unpack <archive> <dir>: (re)unpack when the archive differs from the one unpacked
    local tar=$1 dir=$2 sum
    sum=$(sha256sum "$tar" | cut -d' ' -f1)
    if [ -f "$dir/.adcs-source" ] && [ "$(cat "$dir/.adcs-source")" = "$sum" ]; then
        return 0
    fi
    log "unpacking $(basename "$tar") into $dir"
    rm -rf "$dir"
    mkdir -p "$dir"
    tar -xJf "$tar" -C "$dir"
    echo "$sum" > "$dir/.adcs-source"
}

clone() {  # clone <url> <ref> <commit> <dir>
    local url=$1 ref=$2 commit=$3 dir=$4
    if [ -f "$dir/.adcs-source" ] && [ "$(cat "$dir/.adcs-source")" = "git:$commit" ]; then
        return 0
    fi
    log "no $SHARED/vendor: cloning $url at $commit"
    rm -rf "$dir"
    git clone --quiet "$url" "$dir"
    git -C "$dir" checkout --quiet "$ref"
    case "$(git -C "$dir" rev-parse HEAD)" in
        "$commit"*) ;;
        *) log "$url at $ref is not commit $commit"; exit 1 ;;
    esac
    echo "git:$commit" > "$dir/.adcs-source"
}

if [ -f "$SHARED/vendor/$MP_TAR" ] && [ -f "$SHARED/vendor/$ULAB_TAR" ]; then
    unpack "$SHARED/vendor/$MP_TAR" "$SRC"
    unpack "$SHARED/vendor/$ULAB_TAR" "$ULAB"
else
    clone https://github.com/micropython/micropython.git "$MP_TAG" "$MP_COMMIT" "$SRC"
    clone https://github.com/v923z/micropython-ulab.git "$ULAB_COMMIT" "$ULAB_COMMIT" "$ULAB"
fi
[ -f "$ULAB/code/micropython.mk" ] || { log "$ULAB/code/micropython.mk missing"; exit 1; }

# ---- build dependencies: a 32-bit C toolchain (Debian's gcc-multilib) ------------------------
can_m32() { echo 'int main(void){return 0;}' | gcc -m32 -x c - -o "$OUT/.m32test" >/dev/null 2>&1; }
if ! can_m32; then
    log "gcc -m32 cannot link: installing gcc-multilib with apt-get"
    SUDO=""
    [ "$(id -u)" = 0 ] || SUDO=sudo
    $SUDO apt-get -o DPkg::Lock::Timeout=900 install -y -q gcc-multilib >&2 || {
        $SUDO apt-get -o DPkg::Lock::Timeout=900 update -q >&2
        $SUDO apt-get -o DPkg::Lock::Timeout=900 install -y -q gcc-multilib >&2
    }
    can_m32 || { log "gcc -m32 still cannot link after installing gcc-multilib"; exit 1; }
fi
rm -f "$OUT/.m32test"

# ---- variants, copied into the tree only when changed (keeps make incremental) ----------------
sync_file() {  # sync_file <src> <dst>
    if ! cmp -s "$1" "$2"; then
        mkdir -p "$(dirname "$2")"
        cp "$1" "$2"
    fi
}
for v in adcs32 adcs32f; do
    for f in "$HERE/variants/$v"/*; do
        sync_file "$f" "$SRC/ports/unix/variants/$v/$(basename "$f")"
    done
done

# the frozen set, staged by the same code as the CircuitPython firmware's (boards/pycubed/firmware)
STAGE=$OUT/frozen-stage
(cd "$REPO" && "$PYTHON" -m ground.firmware_stage "$OUT/frozen-stage.new" >/dev/null)
if [ -d "$STAGE" ] && diff -rq "$STAGE" "$OUT/frozen-stage.new" >/dev/null 2>&1; then
    rm -rf "$OUT/frozen-stage.new"
else
    rm -rf "$STAGE"
    mv "$OUT/frozen-stage.new" "$STAGE"
    # the stage keeps the sources' times (copy2): a source edited before the last build would
    # look older than the frozen output and not be frozen again; a new stage is new
    find "$STAGE" -type f -exec touch {} +
fi
MPYLIB=$OUT/no-micropython-lib   # the manifest needs no micropython-lib; make wants a README there
mkdir -p "$MPYLIB"
[ -f "$MPYLIB/README.md" ] || echo "micropython-lib is not used by the adcs32 variants" > "$MPYLIB/README.md"

# ---- build ----------------------------------------------------------------------------------
# MicroPython's makeversionhdr.py asks git for the version: keep it from finding the project's own
# repository above OUT (its commit would change mpversion.h, and relink everything, at every commit)
export GIT_CEILING_DIRECTORIES="$OUT"
# (make -s: only warnings and errors; the unix port builds with -Werror)
make -s -C "$SRC/mpy-cross" -j"$JOBS" >&2
make -s -C "$SRC/ports/unix" VARIANT=adcs32 USER_C_MODULES="$ULAB" -j"$JOBS" >&2
ADCS_FROZEN_DIR="$STAGE" make -s -C "$SRC/ports/unix" VARIANT=adcs32f USER_C_MODULES="$ULAB" \
    MPY_LIB_DIR="$MPYLIB" -j"$JOBS" >&2

link() { ln -sfn "$1" "$2"; }
link "$SRC/ports/unix/build-adcs32/micropython" "$OUT/micropython"
link "$SRC/ports/unix/build-adcs32f/micropython" "$OUT/micropython-frozen"
link "$SRC/mpy-cross/build/mpy-cross" "$OUT/mpy-cross"
"$OUT/micropython" -c "import sys, ulab; assert sys.maxsize == 2**31 - 1, 'not 32-bit'; \
assert ulab.__version__ == '6.5.3-2D', ulab.__version__" || { log "built interpreter is not as configured"; exit 1; }
log "ok: $OUT/micropython, $OUT/micropython-frozen, $OUT/mpy-cross"
