#!/bin/sh
# Submit an experiment to Slurm as N array tasks and a merge that runs after all succeed.
#
#   experiments/cluster/submit.sh experiments/paper.toml 8 results/paper
set -eu
if [ "$#" -ne 3 ]; then
    echo "usage: $0 EXPERIMENT.toml N OUT" >&2
    exit 2
fi
file=$1
n=$2
out=$3
here=$(dirname "$0")
array=$(sbatch --parsable --array="1-$n" "$here/slurm.sbatch" "$file" "$out")
dirs=$(seq 1 "$n" | sed "s|^|$out.shards/|" | tr '\n' ' ')
sbatch --dependency="afterok:$array" --job-name=lagrt-merge \
    --wrap "${LAGRT:-lagrt} experiment merge $dirs --out $out"
