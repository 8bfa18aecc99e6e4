#!/bin/bash
# A sweep as a Slurm array job: one shard per array task, merged by a dependent job.
#
#   sbatch --array=0-15 examples/cluster/slurm.sh examples/sweep/remus-robustness.toml /shared/sweeps/remus
#   # when it has finished (or at once, with a dependency):
#   sbatch --dependency=afterok:<JOBID> --wrap "auv sweep merge /shared/sweeps/remus"
#
# Slurm sets SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_COUNT and SLURM_ARRAY_TASK_MIN;
# `auv sweep` reads them, so each task runs the samples k with k mod N = its index and
# writes part-IIIII-of-NNNNN.parquet and its manifest into the shared folder, atomically
# (a task that is killed or requeued leaves no partial part; a rerun replaces it).
# The first task to start records the sweep's shard count and first id in OUT/shards.json;
# every later task uses them, so rerunning one failed task the usual way,
#   sbatch --array=1 examples/cluster/slurm.sh PLAN OUT
# (whose own SLURM_ARRAY_TASK_COUNT is 1) computes shard 1 of the original 16.
#SBATCH --job-name=auv-sweep
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=01:00:00
#SBATCH --output=auv-sweep-%A_%a.log
set -euo pipefail
PLAN=${1:?usage: sbatch --array=0-N slurm.sh PLAN.toml OUT_DIR}
OUT=${2:?usage: sbatch --array=0-N slurm.sh PLAN.toml OUT_DIR}
# every task uses the cores Slurm gave it
exec auv sweep "$PLAN" --out "$OUT" --threads "${SLURM_CPUS_PER_TASK:-1}" --quiet
