#!/usr/bin/env bash
# Packs a directory of runs into one .tgz that continues them on another machine:
#
#   benchmarks/pack_runs.sh runs/paper state.tgz     # there: tar xzf state.tgz -C runs/paper
#
# A finished run (it has metrics.json) keeps no checkpoints, since it is never trained again; an
# unfinished one keeps only its newest finished checkpoint (one with its checksum: a save cut
# short has none) and that checksum, which is what --resume restores. A data/ folder at the top
# stays behind (`jaxthesis data make` regenerates it; on another GPU the same up to rounding, not
# the same bytes: benchmarks/RESULTS.md).
set -eu
[ $# -eq 2 ] || { sed -n "2,/^set -eu/p" "$0" | grep "^#"; exit 2; }
src=${1%/} dest=$2
[ -d "$src" ] || { echo "pack_runs.sh: no directory $src" >&2; exit 2; }
excl=()
while IFS= read -r ck; do
  rel=./${ck#"$src"/}
  if [ -f "${ck%/checkpoints}/metrics.json" ]; then excl+=("--exclude=$rel"); continue; fi
  newest=$(for step in $(ls "$ck" | grep -E '^[0-9]+$'); do
    [ -f "$ck/$step.sha256" ] && echo "$step"; done | sort -n | tail -1 || true)
  for f in $(ls "$ck"); do
    case $f in "$newest"|"$newest.sha256") ;; *) excl+=("--exclude=$rel/$f") ;; esac
  done
done < <(find "$src" -type d -name checkpoints)
tar czf "$dest" -C "$src" ${excl[@]+"${excl[@]}"} --exclude=./data .
