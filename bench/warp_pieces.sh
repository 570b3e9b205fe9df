#!/usr/bin/env bash
# Prepares NVIDIA Warp for the GPU machine, which lacks it (docs/development.md, "MJX-Warp on the GPU machine"):
# the warp-lang 1.18.0 wheel for its Python 3.12 (148,811,186 bytes: more than the 64 MiB a command may carry,
# the working tree included) as its files packed with xz, split into parts of at most PART_MIB MiB (default 30:
# a part and the 27 MiB working tree travel in one command), in .devwarp/ (ignored by git):
#   .devwarp/parts/warp.tar.xz.NN   the parts, in order
#   .devwarp/MANIFEST               "sha256  name" of every part, then of the whole warp.tar.xz and of the wheel
# Measured (2026-12-18): xz -9 of the wheel itself saves 1 % (its members are deflated already); of all its files,
# 32 %: 100,826,976 bytes, 4 parts instead of the wheel's 5. Without what a GPU run never imports (below):
# 79,316,628 bytes, 3 parts (2026-12-23). A wheel is a zip of its site-packages files, and this one has no .data
# folder or entry points, so unpacking it is its install (as bench/pack_device_site.sh).
# One or more parts and MANIFEST travel with each `bench/gpu_run.sh warp-install` on the same warm machine;
# the command that completes the set checks, joins and unpacks them into /tmp/site. Nothing here is committed.
#   bench/warp_pieces.sh                          download the wheel (pip), then pack and split it
#   WARP_WHEEL=path/to.whl bench/warp_pieces.sh   a wheel already downloaded (checked against WHEEL_SHA256)
set -euo pipefail
top=$(git rev-parse --show-toplevel)
cd "$top"
WHEEL=warp_lang-1.18.0-py3-none-manylinux_2_28_x86_64.whl
WHEEL_SHA256=090962bfae7dd22ade0d8e0258f41635e0e58980f15bcc9e7a7d312819dfe440   # PyPI's warp-lang 1.18.0
PART_MIB=${PART_MIB:-30}
mkdir -p .devwarp
wheel=${WARP_WHEEL:-.devwarp/$WHEEL}
if [ ! -f "$wheel" ]; then
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
    --platform manylinux_2_28_x86_64 -d .devwarp warp-lang==1.18.0
fi
echo "$WHEEL_SHA256  $wheel" | sha256sum -c --quiet - || { echo "$wheel is not PyPI's $WHEEL" >&2; exit 1; }
if unzip -l "$wheel" | grep -q '\.data/'; then echo "$wheel has a .data folder: install it with pip" >&2; exit 1; fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
unzip -q "$wheel" -d "$tmp/site"
# what a GPU run never imports (measured on an H100, 2026-12-23: MJX-Warp trained without them): the CPU
# kernel compiler warp-clang.so (CUDA kernels go through NVRTC in warp.so), the examples and warp's own tests;
# 388 MB -> about 250 MB unpacked, 100.8 MB -> about 79 MB packed: 3 parts of 30 MiB instead of 4
rm -rf "$tmp/site/warp/bin/warp-clang.so" "$tmp/site/warp/examples" "$tmp/site/warp/tests"
tar cf - -C "$tmp/site" . | xz -T0 -9 > "$tmp/warp.tar.xz"
rm -rf .devwarp/parts && mkdir -p .devwarp/parts
split -b "${PART_MIB}M" -d -a 2 "$tmp/warp.tar.xz" .devwarp/parts/warp.tar.xz.
{ (cd .devwarp/parts && sha256sum warp.tar.xz.*); (cd "$tmp" && sha256sum warp.tar.xz); echo "$WHEEL_SHA256  $WHEEL"; } \
  > .devwarp/MANIFEST
n=$(ls .devwarp/parts | wc -l)
echo "$(stat -c %s "$wheel") bytes of wheel, $(du -sb "$tmp/site" | cut -f1) unpacked -> $(stat -c %s "$tmp/warp.tar.xz")" \
     "bytes of tar.xz in $n parts of at most $PART_MIB MiB:"
ls -l .devwarp/parts | awk 'NR > 1 {print "  .devwarp/parts/" $NF, $5, "bytes"}'
echo "carry .devwarp/MANIFEST and one part with each of $n commands 'bench/gpu_run.sh warp-install' (one warm machine)"
