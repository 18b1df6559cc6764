#!/usr/bin/env bash
# One run of a training sweep planned with `plume sweep plan --dir DIR ...`: array task K
# trains run K into DIR/run-K and writes its manifest last (a failed or killed task leaves
# none, and `plume sweep collect DIR --missing` lists it). `scripts/slurm/plume-slurm sweep`
# submits, waits, resubmits the runs without a manifest, and ranks them.
#
#   sbatch --array=0-$((RUNS-1)) --output=DIR/logs/task-%a.log scripts/slurm/sweep.sbatch DIR
#
# PLUME is the plume binary (default: `plume` on PATH).
#SBATCH --job-name=plume-sweep
#SBATCH --cpus-per-task=1
#SBATCH --ntasks=1
set -euo pipefail
task=${SLURM_ARRAY_TASK_ID:?not an array task: submit with --array}
exec "${PLUME:-plume}" sweep run "$1" --task "$task"
