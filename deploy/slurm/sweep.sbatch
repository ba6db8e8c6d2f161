#!/usr/bin/env bash
# A sweep over seeds on SLURM: a job array with one task per seed, each task a whole kinevo run
# (its master and its workers, as deploy/slurm/kinevo.sbatch runs them) in SWEEP_DIR/seed-K.
#
#   sbatch --array=1-5 deploy/slurm/sweep.sbatch EXPERIMENT.toml|PRESET /shared/sweeps/NAME
#   sbatch --array=1-5 --nodes=4 deploy/slurm/sweep.sbatch grasp-pure /shared/sweeps/grasp-pure
#
# The array index is the seed. The folders are those `kinevo sweep` makes, so `kinevo report
# SWEEP_DIR` summarises it, and `kinevo sweep` on the same folder continues or skips its seeds.
# Submit from the repository root (the task runs kinevo.sbatch from there), or set
# KINEVO_JOB_SCRIPT to kinevo.sbatch's path; the rest of the environment is kinevo.sbatch's.
#
#SBATCH --job-name=kinevo-sweep
#SBATCH --array=1-5
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --signal=B:TERM@300
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=kinevo-sweep-%A_%a.log
set -uo pipefail

usage="usage: sbatch --array=1-5 sweep.sbatch EXPERIMENT.toml|PRESET SWEEP_DIR"
experiment=${1:?$usage}
sweep_dir=${2:?$usage}
seed=${SLURM_ARRAY_TASK_ID:?sweep.sbatch runs as a job array (one task per seed): $usage}
job_script=${KINEVO_JOB_SCRIPT:-${SLURM_SUBMIT_DIR:-.}/deploy/slurm/kinevo.sbatch}
if [ ! -r "$job_script" ]; then
  echo "sweep.sbatch: no kinevo.sbatch at $job_script: submit from the repository root or set KINEVO_JOB_SCRIPT" >&2
  exit 1
fi

echo "sweep.sbatch: array job ${SLURM_ARRAY_JOB_ID:-?} task $seed: seed $seed in $sweep_dir/seed-$seed"
# exec: the task's shell becomes kinevo.sbatch's, so SLURM's SIGTERM before the time limit
# reaches its handler (checkpoint, requeue this task, resume).
KINEVO_SEED=$seed exec bash "$job_script" "$experiment" "$sweep_dir/seed-$seed"
