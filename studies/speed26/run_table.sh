#!/bin/bash
# Before/after pairs of `sar-viz bench --no-components --json`, one sitting.
# usage (from the repository root): studies/speed26/run_table.sh OUTDIR BEFORE_TREE AFTER_TREE
# (PYTHON: an interpreter with sar_viz installed; each tree is put first on PYTHONPATH, and
# python -P keeps the working directory off sys.path: run from the repository root, -m would
# otherwise import the working tree's sar_viz for both trees, as it did before this fix; and
# run trees older than 8deb0e0's successor from a folder without a sar_viz in it, e.g. /tmp:
# their MPC helper process ran `python -m` without -P and imported the working directory's)
out=$1; shift
trees=${*:?give the source trees to compare, e.g. /path/to/before /path/to/after}
mkdir -p $out
grep -E "^cpu " /proc/stat > $out/stat_start.txt
# SPECS: "scenario steps;scenario steps;..." (default: the four below); MPC: --mpc-processes
IFS=';' read -ra specs <<< "${SPECS:-paper_default 200;large_area 1000;bench_scenarios/area_120x80.toml 1000;huge_area 500}"
for spec in "${specs[@]}"; do
  set -- $spec
  label=$(basename $1 .toml)
  for tree in $trees; do
    tag=$(basename $tree)
    echo "$(date +%T) $label $tag"
    (OPENBLAS_NUM_THREADS=1 PYTHONPATH=$tree ${PYTHON:-python} -P -m sar_viz.cli bench --scenario $1 --steps $2 --no-components --json ${MPC:+--mpc-processes $MPC} > $out/${label}_${tag}.json 2> $out/${label}_${tag}.err)
  done
done
grep -E "^cpu " /proc/stat > $out/stat_end.txt
echo done
