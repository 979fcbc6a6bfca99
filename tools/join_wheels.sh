#!/usr/bin/env bash
# Join the wheels that tools/split_wheel.sh cut for the trip to the GPU machine (docs/warp.md):
# for each DIR/parts/<wheel>.sha256, concatenate DIR/parts/<wheel>.part-* into DIR/<wheel> and keep
# it only if its checksum holds; with a part missing, say which are there and leave no wheel.
#
#   tools/join_wheels.sh [DIR]      # default .whl
set -uo pipefail
dir=${1:-.whl}
for sum in "$dir"/parts/*.sha256; do
  [[ -f $sum ]] || continue
  name=$(basename "$sum" .sha256)
  [[ -f $dir/$name ]] && (cd "$dir" && sha256sum -c --status "parts/$name.sha256") && continue
  cat "$dir"/parts/"$name".part-* > "$dir/$name" 2>/dev/null
  if (cd "$dir" && sha256sum -c --status "parts/$name.sha256"); then
    echo "joined $dir/$name from $(ls "$dir"/parts/"$name".part-* | wc -l) parts"
  else
    echo "NOT joined: $dir/$name (parts there: $(ls "$dir"/parts/"$name".part-* 2>/dev/null | xargs -n1 basename | tr '\n' ' ')); carry the missing ones (docs/warp.md)"
    rm -f "$dir/$name"
  fi
done
