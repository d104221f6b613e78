#!/bin/bash
# One migration case per array task, continued across wall-time limits from its checkpoints, then one
# table. From the repository root, after `make setup`:
#   .venv/bin/xcheck run scenes/migration_reference.toml --method sph --case 0 --plan   # atoms, steps, core-hours
#   sbatch --array=0-17 cluster/migration_array.sbatch scenes/migration_reference.toml sph results/migration_reference
# Resubmit the same line for the tasks whose job hit --time (`sacct` shows TIMEOUT): each continues from
# its newest checkpoint (restart file, written every migration.checkpoint_interval) instead of starting
# over; a finished case is read back, not rerun. Once every case has finished:
#   .venv/bin/xcheck compare scenes/migration_reference.toml --out results/migration_reference --resume
# writes report.html and campaign.csv with one row per case. Slurm sends SIGTERM at the limit
# (--signal=B: sends it to the batch shell, which exec made xcheck, 120 s before the limit): xcheck
# stops LAMMPS, keeps the logs and marks the case interrupted.
#SBATCH --job-name=xcheck-migration
#SBATCH --ntasks=32
#SBATCH --time=24:00:00
#SBATCH --signal=B:TERM@120
#SBATCH --output=slurm-%x-%A_%a.out
set -euo pipefail
scene=$1 method=$2 out=$3
exec .venv/bin/xcheck run "$scene" --method "$method" --np "${SLURM_NTASKS:-1}" --case "$SLURM_ARRAY_TASK_ID" \
    --out "$out" --resume
