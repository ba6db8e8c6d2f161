#!/usr/bin/env bash
# kinevo on a SLURM allocation: the master on the first node, one worker on every node.
#
#   sbatch --nodes=4 deploy/slurm/kinevo.sbatch EXPERIMENT.toml|PRESET /shared/runs/NAME
#
# (A sweep over seeds is a job array of these: deploy/slurm/sweep.sbatch.)
# The run directory must be on storage every node sees. Before the time limit SLURM sends
# SIGTERM (--signal below); the master then writes a checkpoint, and the job requeues itself
# and resumes from that checkpoint when it runs again. Environment:
#   KINEVO             the kinevo binary (default: kinevo on PATH)
#   KINEVO_PORT        the master's port (default: 20000 + job id mod 20000)
#   KINEVO_TOKEN_FILE  a file holding the shared worker token (optional)
#   KINEVO_TLS_DIR     a folder with cert.pem, key.pem and ca.pem to serve TLS (optional)
#   KINEVO_SEED        the run's seed, instead of the experiment's (optional; sweep.sbatch sets it)
#
#SBATCH --job-name=kinevo
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive
#SBATCH --signal=B:TERM@300
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=kinevo-%j.log
set -uo pipefail

experiment=${1:?usage: sbatch kinevo.sbatch EXPERIMENT.toml|PRESET RUN_DIR}
run_dir=${2:?usage: sbatch kinevo.sbatch EXPERIMENT.toml|PRESET RUN_DIR}
kinevo=${KINEVO:-kinevo}
port=${KINEVO_PORT:-$((20000 + SLURM_JOB_ID % 20000))}
head=$(hostname -s)
[ -n "${SLURM_JOB_NODELIST:-}" ] && head=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
head_addr=$(scontrol show node "$head" | grep -o 'NodeAddr=[^ ]*' | cut -d= -f2)
head_addr=${head_addr:-$head}

common=()
scheme=http
if [ -n "${KINEVO_TOKEN_FILE:-}" ]; then common+=(--token-file "$KINEVO_TOKEN_FILE"); fi
master_tls=()
worker_tls=()
if [ -n "${KINEVO_TLS_DIR:-}" ]; then
  scheme=https
  master_tls=(--tls-cert "$KINEVO_TLS_DIR/cert.pem" --tls-key "$KINEVO_TLS_DIR/key.pem")
  worker_tls=(--tls-ca "$KINEVO_TLS_DIR/ca.pem")
fi

mkdir -p "$run_dir"
if compgen -G "$run_dir/checkpoints/checkpoint-*.kvck" >/dev/null; then
  start=(--resume)
  echo "kinevo.sbatch: job $SLURM_JOB_ID (restart ${SLURM_RESTART_COUNT:-0}): resuming $run_dir"
else
  start=(--experiment "$experiment")
  if [ -n "${KINEVO_SEED:-}" ]; then start+=(--seed "$KINEVO_SEED"); fi
  echo "kinevo.sbatch: job $SLURM_JOB_ID: starting $run_dir from $experiment${KINEVO_SEED:+ with seed $KINEVO_SEED}"
fi

# The batch script runs on the first node: the master is its own child there, so SIGTERM
# reaches it directly; the workers are one step on every node of the allocation, sharing it
# with the master (--overlap), which needs little CPU.
"$kinevo" master --run-dir "$run_dir" --listen "0.0.0.0:$port" "${start[@]}" "${common[@]}" "${master_tls[@]}" &
master=$!
srun --ntasks-per-node=1 --overlap --kill-on-bad-exit=0 \
  "$kinevo" worker --master "$scheme://$head_addr:$port" "${common[@]}" "${worker_tls[@]}" &
workers=$!

stopping=0
on_term() {
  stopping=1
  echo "kinevo.sbatch: SIGTERM: the master checkpoints; the job requeues and resumes"
  kill -TERM "$master" 2>/dev/null
}
trap on_term TERM

# `wait` returns early when the trap fires: keep waiting for the master itself.
status=0
while kill -0 "$master" 2>/dev/null; do
  wait "$master"
  status=$?
done
kill -TERM "$workers" 2>/dev/null
wait "$workers" 2>/dev/null

if [ "$stopping" = 1 ]; then
  scontrol requeue "$SLURM_JOB_ID"
  exit 0
fi
exit "$status"
