#!/usr/bin/env bash
# One shard of a sharded `plume eval`: array task I runs shard I/N and writes PARTS/part-I.json
# (atomically: a task that fails or is killed leaves no part, and `plume merge` names it as
# missing). Submit it as an array of N tasks; `scripts/slurm/plume-slurm eval` does, waits,
# resubmits the tasks whose part is missing, and merges.
#
#   sbatch --array=0-$((N-1)) --output=PARTS/logs/task-%a.log \
#       scripts/slurm/eval.sbatch PARTS N --case CASE --policy P --episodes E --seed S
#
# N is given, not taken from SLURM_ARRAY_TASK_COUNT: a resubmission of only the failed tasks
# (--array=2,5) is a smaller array of the same N shards. PLUME is the plume binary (default:
# `plume` on PATH).
#SBATCH --job-name=plume-eval
#SBATCH --cpus-per-task=1
#SBATCH --ntasks=1
set -euo pipefail
parts=$1
shards=$2
shift 2
task=${SLURM_ARRAY_TASK_ID:?not an array task: submit with --array}
exec "${PLUME:-plume}" eval "$@" --quiet --threads "${SLURM_CPUS_PER_TASK:-1}" \
    --shard "$task/$shards" --out "$parts/part-$task.json"
