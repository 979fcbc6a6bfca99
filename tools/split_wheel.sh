#!/usr/bin/env bash
# Split wheels too large for one device call (64 MiB carried per call) into parts that
# tools/gpu_run.sh joins again on the GPU machine (docs/warp.md, "Getting warp-lang there").
#
#   tools/split_wheel.sh [--keep] WHEEL...     # default: every $KB_WHEEL_DIR/*.whl (.whl/) over the part size
#
# Each WHEEL becomes .whl/parts/<wheel>.part-00, -01, ... of KB_PART_MIB MiB (default 36: with the
# 17.5 MiB working tree and a few small wheels that travel in the same call, a part stays under the
# 64 MiB a call carries)
# and .whl/parts/<wheel>.sha256 (its checksum, which the join checks). The wheel itself then
# moves to .whl/big/ (unless --keep), so that carrying .whl/*.whl never picks it up whole;
# carry the parts one call at a time (docs/warp.md lists the calls).
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${KB_WHEEL_DIR:-.whl}
part_mib=${KB_PART_MIB:-36}
keep=0
[[ ${1:-} == --keep ]] && { keep=1; shift; }
wheels=("$@")
if (( ${#wheels[@]} == 0 )); then
  for w in "$dir"/*.whl; do
    [[ -f $w ]] && (( $(stat -c %s "$w") > part_mib * 1048576 )) && wheels+=("$w")
  done
fi
(( ${#wheels[@]} )) || { echo "no wheel over ${part_mib} MiB in $dir/"; exit 0; }
mkdir -p "$dir/parts" "$dir/big"
for w in "${wheels[@]}"; do
  name=$(basename "$w")
  rm -f "$dir/parts/$name".part-* "$dir/parts/$name.sha256"
  split -b "${part_mib}M" -d -a 2 "$w" "$dir/parts/$name.part-"
  (cd "$(dirname "$w")" && sha256sum "$name") > "$dir/parts/$name.sha256"
  echo "$name: $(stat -c %s "$w") bytes -> $(ls "$dir/parts/$name".part-* | wc -l) parts:"
  ls -l "$dir/parts/$name".part-* "$dir/parts/$name.sha256" | awk '{print "  " $5 "  " $9}'
  (( keep )) || mv "$w" "$dir/big/"
done
