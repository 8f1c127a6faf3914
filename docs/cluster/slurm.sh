#!/usr/bin/env bash
# A campaign as a Slurm job array: task K of N runs shard K/N into its own directory on the shared
# file system; a last job (afterok) merges the shards. Every shard is a pure function of the
# campaign file and K/N, so a requeued task gives the same rows.
#
#     sbatch --array=1-16 docs/cluster/slurm.sh inputs/campaigns/mass_wind.toml /shared/mass_wind
#     sbatch --dependency=afterok:<array job id> --wrap \
#         "mluas-server campaign merge /shared/mass_wind/shard-*-of-16 --out /shared/mass_wind/merged"
#
#SBATCH --job-name=mluas-campaign
#SBATCH --cpus-per-task=4
#SBATCH --time=01:00:00
set -euo pipefail
config=$1
out=$2
k=${SLURM_ARRAY_TASK_ID}
n=${SLURM_ARRAY_TASK_COUNT}
mluas-server campaign --config "$config" --out "$out/shard-$k-of-$n" --shard "$k/$n" --jobs "${SLURM_CPUS_PER_TASK}"
