#!/bin/sh
# Run an experiment as N shards on one machine, N at a time, then merge them into the
# folder a single run would write. GNU parallel when installed, else xargs -P.
#
#   experiments/cluster/parallel.sh experiments/paper.toml 4 results/paper
#
# LAGRT names the binary (default: lagrt on PATH). The shards share the machine's cores,
# so their times compete: for timing tables, give each shard a core (threads = 1 in the
# file and N at most the core count) or run the shards on separate nodes (slurm.sbatch).
set -eu
if [ "$#" -ne 3 ]; then
    echo "usage: $0 EXPERIMENT.toml N OUT" >&2
    exit 2
fi
file=$1
n=$2
out=$3
lagrt=${LAGRT:-lagrt}
shards="$out.shards"
mkdir -p "$shards"
if command -v parallel >/dev/null 2>&1; then
    seq 1 "$n" | parallel -j "$n" "$lagrt" experiment "$file" --shard "{}/$n" --out "$shards/{}"
else
    seq 1 "$n" | xargs -P "$n" -I{} "$lagrt" experiment "$file" --shard "{}/$n" --out "$shards/{}"
fi
# shellcheck disable=SC2046
"$lagrt" experiment merge $(seq 1 "$n" | sed "s|^|$shards/|") --out "$out"
