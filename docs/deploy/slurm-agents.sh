#!/usr/bin/env bash
# A campaign's agents as a Slurm job array: each array task is one `hssv agent` on one node,
# with every core of it, that exits once the queue has had no work for it for 60 s — so the
# scheduler gets the node back as soon as the campaign is done.
#
#   sbatch --array=1-100 docs/deploy/slurm-agents.sh      # 100 nodes
#
# HSSV_SERVER is the lab's server; HSSV_TOKEN an agent token made by an operator with
#   hssv token create --role agent --name slurm-campaign
#SBATCH --job-name=hssv-agents
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=8
#SBATCH --time=04:00:00
#SBATCH --output=hssv-agent-%A_%a.log
set -euo pipefail
: "${HSSV_SERVER:?set HSSV_SERVER, e.g. http://hssv.lab:8080}"
: "${HSSV_TOKEN:?set HSSV_TOKEN to an agent token}"
export HSSV_TOKEN
srun hssv agent --server "$HSSV_SERVER" \
  --slots "${SLURM_CPUS_PER_TASK}" \
  --name "slurm-${SLURM_ARRAY_JOB_ID}-${SLURM_ARRAY_TASK_ID}" \
  --work-dir "${TMPDIR:-/tmp}/hssv-agent-${SLURM_JOB_ID}" \
  --exit-when-idle 60
