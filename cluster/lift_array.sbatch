#!/bin/bash
# One lift position per array task, then one report. From the repository root, after `make setup`:
#   sbatch --array=0-5 cluster/lift_array.sbatch scenes/lift_sphere.toml sph results/lift_sphere
#   sbatch --array=0-5 cluster/lift_array.sbatch scenes/lift_sphere.toml foam results/lift_sphere
# and, once every task has finished (or with `--dependency=afterok:<job ids>`):
#   .venv/bin/xcheck compare scenes/lift_sphere.toml --out results/lift_sphere --resume
# Task K runs position K of the scene's lift.positions (0-based; --array=0-(N-1) for N positions)
# into <out>/<method>/<line><position>/, the folder `compare --resume` reads back instead of rerunning.
# A single-rank engine build: set --ntasks=1; LAMMPS uses the wheel's mpirun, OpenFOAM its own.
#SBATCH --job-name=xcheck-lift
#SBATCH --ntasks=8
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%x-%A_%a.out
set -euo pipefail
scene=$1 method=$2 out=$3
.venv/bin/xcheck run "$scene" --method "$method" --np "${SLURM_NTASKS:-1}" --case "$SLURM_ARRAY_TASK_ID" --out "$out"
