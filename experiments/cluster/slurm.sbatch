#!/bin/bash
# One shard of an experiment per Slurm array task; submit.sh adds the merge.
#
#   sbatch --array=1-8 experiments/cluster/slurm.sbatch experiments/paper.toml results/paper
#
# Every task runs `lagrt experiment FILE --shard K/N --out OUT.shards/K` with K its task id
# and N the array's size. A node to itself keeps the times free of other jobs' load.
#SBATCH --job-name=lagrt-shard
#SBATCH --cpus-per-task=2
#SBATCH --exclusive
#SBATCH --output=lagrt-%A_%a.log
set -euo pipefail
file=${1:?usage: sbatch --array=1-N slurm.sbatch EXPERIMENT.toml OUT}
out=${2:?usage: sbatch --array=1-N slurm.sbatch EXPERIMENT.toml OUT}
k=${SLURM_ARRAY_TASK_ID:?run with sbatch --array=1-N}
n=${SLURM_ARRAY_TASK_COUNT:-$SLURM_ARRAY_TASK_MAX}
"${LAGRT:-lagrt}" experiment "$file" --shard "$k/$n" --out "$out.shards/$k"
