#!/usr/bin/env bash
# Packs the GPU machine's missing packages (the wheels ../shared/tools/device-wheels.sh put in .whl/) as one
# unpacked site folder compressed with xz: .devsite/site.tar.xz (6.2 MB instead of the wheels' 34 MB), for
# commands whose carried tree would pass the 64 MiB limit with the wheels. bench/gpu_run.sh unpacks it into
# /tmp/site when .whl/ is not carried. A wheel is a zip of its site-packages files; these (tyro and its dependencies included, docs/development.md) have no
# .data folders or entry points that pip would install besides, so unzipping them is their install.
set -euo pipefail
top=$(git rev-parse --show-toplevel)
cd "$top"
ls .whl/*.whl > /dev/null || { echo "no wheels in .whl/: run ../shared/tools/device-wheels.sh first" >&2; exit 1; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for w in .whl/*.whl; do
  unzip -q -o "$w" -d "$tmp/site"
  if unzip -l "$w" | grep -q '\.data/'; then echo "$w has a .data folder: install it with pip instead" >&2; exit 1; fi
done
# never imported by pmx (mujoco's experimental studio/viewer, its filament renderer, MJX's test models and
# tests): 97 MB -> 36 MB unpacked, 19 MB -> 6.2 MB packed; `import mujoco`, mjx and brax do not read them
rm -rf "$tmp/site/mujoco/experimental" "$tmp/site/mujoco/mjx/test_data" "$tmp/site"/mujoco/_render_filament*
find "$tmp/site/mujoco/mjx" -name '*_test.py' -delete
mkdir -p .devsite
grep -qx '/.devsite/' .git/info/exclude 2>/dev/null || echo '/.devsite/' >> .git/info/exclude
tar cJf .devsite/site.tar.xz -C "$tmp/site" .
du -h .devsite/site.tar.xz
