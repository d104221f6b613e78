// SPDX-License-Identifier: MIT
/* fix ID group sph/regularise N cutoff h [density shepard | density summation rho0 lattice_sum]
                                 [shift fickian moving-group D cap deadband] [plane x|y|z lo hi] ...

Every N steps, at post_force (and at a run's set-up on such a step, once per step), on each rank's
own particles with its ghosts (LAMMPS' ghosts reach the pair cutoff plus the skin, at least h):

- density shepard: each particle of the fix's group gets its Shepard kernel average over all
  neighbours within h (every type), rho_i <- sum_j m_j W_ij / sum_j (m_j / rho_j) W_ij, which keeps a
  uniform density exactly and removes the particle-scale noise (Colagrossi & Landrini 2003);
- density summation: rho_i <- rho0 sum_j (m_j / m_i) W_ij / lattice_sum, lattice_sum the perfect
  lattice's kernel sum about a site (so a lattice keeps rho0 exactly);
- shift fickian: each particle of moving-group is moved down the gradient of the kernel
  concentration C_i = sum_j (m_j / rho_j) W_ij, dr_i = -D h^2 grad C_i (Lind et al. 2012), from the
  densities before the filter; only the part of h |grad C| above deadband moves a particle (lattice
  planes sliding past one another in a shear are left alone), a move is at most cap long, and
  within h of a plane only its components along the plane are kept.

W is the 3-D Lucy kernel (the SPH package's), cut off at h. Every neighbour is found by the fix's
own binning, not by a neighbour list: the decks exclude wall-wall and body-body pairs from theirs,
and a wall's or a body's density needs them. The ghosts' densities are those of the step's last
forward communication; a moved particle's ghosts follow at the next step's.
Global vector: [1] calls so far, [2] seconds spent in them (the slowest rank), [3] seconds since the
fix was made (its share of the run: [2] / [3]); [2] and [3] are reduced over the ranks, so every rank
must ask for them together (a thermo keyword, print, an equal-style variable), never one alone. */

#include "fix_sph_regularise.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "group.h"
#include "update.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <mpi.h>

using namespace LAMMPS_NS;
using namespace FixConst;

static constexpr double LUCY_GRADIENT = 315.0 / (4.0 * M_PI);    // grad_i W_ij = -LUCY_GRADIENT (1 - q)^2 / h^5 (x_i - x_j)

FixSPHRegularise::FixSPHRegularise(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), cutoff(0.0), density(NONE), rho0(0.0), lattice_sum(0.0), shifting(false),
    shift_groupbit(0), coefficient(0.0), cap(0.0), deadband(0.0), last_step(-1), calls(0), seconds(0.0),
    created(MPI_Wtime())
{
  if (narg < 6) error->all(FLERR, "fix sph/regularise: expected N cutoff h [density ...] [shift ...] [plane ...]");
  nevery = utils::inumeric(FLERR, arg[3], false, lmp);
  if (nevery <= 0) error->all(FLERR, "fix sph/regularise: N = {} must be positive", arg[3]);
  vector_flag = 1;
  size_vector = 3;
  global_freq = 1;
  extvector = 0;

  int iarg = 4;
  auto need = [&](int count) {
    if (iarg + count > narg) error->all(FLERR, "fix sph/regularise: {} needs {} values", arg[iarg], count - 1);
  };
  while (iarg < narg) {
    if (strcmp(arg[iarg], "cutoff") == 0) {
      need(2);
      cutoff = utils::numeric(FLERR, arg[iarg + 1], false, lmp);
      iarg += 2;
    } else if (strcmp(arg[iarg], "density") == 0) {
      need(2);
      if (strcmp(arg[iarg + 1], "none") == 0) {
        density = NONE;
        iarg += 2;
      } else if (strcmp(arg[iarg + 1], "shepard") == 0) {
        density = SHEPARD;
        iarg += 2;
      } else if (strcmp(arg[iarg + 1], "summation") == 0) {
        need(4);
        density = SUMMATION;
        rho0 = utils::numeric(FLERR, arg[iarg + 2], false, lmp);
        lattice_sum = utils::numeric(FLERR, arg[iarg + 3], false, lmp);
        if (rho0 <= 0.0 || lattice_sum <= 0.0) error->all(FLERR, "fix sph/regularise: summation needs rho0 > 0, lattice_sum > 0");
        iarg += 4;
      } else {
        error->all(FLERR, "fix sph/regularise: density {} is not one of none, shepard, summation", arg[iarg + 1]);
      }
    } else if (strcmp(arg[iarg], "shift") == 0) {
      need(2);
      if (strcmp(arg[iarg + 1], "none") == 0) {
        iarg += 2;
        continue;
      }
      if (strcmp(arg[iarg + 1], "fickian") != 0) error->all(FLERR, "fix sph/regularise: shift {} is not one of none, fickian", arg[iarg + 1]);
      need(6);
      int moving = group->find(arg[iarg + 2]);
      if (moving < 0) error->all(FLERR, "fix sph/regularise: no group {}", arg[iarg + 2]);
      shifting = true;
      shift_groupbit = group->bitmask[moving];
      coefficient = utils::numeric(FLERR, arg[iarg + 3], false, lmp);
      cap = utils::numeric(FLERR, arg[iarg + 4], false, lmp);
      deadband = utils::numeric(FLERR, arg[iarg + 5], false, lmp);
      if (coefficient <= 0.0 || cap <= 0.0 || deadband < 0.0) error->all(FLERR, "fix sph/regularise: shift needs D > 0, cap > 0, deadband >= 0");
      iarg += 6;
    } else if (strcmp(arg[iarg], "plane") == 0) {
      need(4);
      const char *axes = "xyz";
      const char *found = strlen(arg[iarg + 1]) == 1 ? strchr(axes, arg[iarg + 1][0]) : nullptr;
      if (found == nullptr) error->all(FLERR, "fix sph/regularise: plane axis {} is not x, y or z", arg[iarg + 1]);
      planes.push_back({static_cast<int>(found - axes), utils::numeric(FLERR, arg[iarg + 2], false, lmp),
                        utils::numeric(FLERR, arg[iarg + 3], false, lmp)});
      iarg += 4;
    } else {
      error->all(FLERR, "fix sph/regularise: unknown keyword {}", arg[iarg]);
    }
  }
  if (cutoff <= 0.0) error->all(FLERR, "fix sph/regularise: needs cutoff h > 0");
}

int FixSPHRegularise::setmask()
{
  return POST_FORCE;
}

void FixSPHRegularise::init()
{
  if (!atom->rho_flag) error->all(FLERR, "fix sph/regularise needs per-atom densities (atom_style sph)");
}

void FixSPHRegularise::setup(int)
{
  if (comm->get_comm_cutoff() < cutoff)
    error->all(FLERR, "fix sph/regularise: the ghosts reach {}, less than the cutoff {}", comm->get_comm_cutoff(), cutoff);
  if (update->ntimestep % nevery == 0) regularise();
}

void FixSPHRegularise::post_force(int)
{
  if (update->ntimestep % nevery == 0) regularise();
}

double FixSPHRegularise::compute_vector(int n)
{
  if (n == 0) return static_cast<double>(calls);
  double slowest = 0.0, mine = n == 1 ? seconds : MPI_Wtime() - created;
  MPI_Allreduce(&mine, &slowest, 1, MPI_DOUBLE, MPI_MAX, world);
  return slowest;
}

// every particle, local and ghost, into cells at least h/3 wide over their bounding box, sorted by
// cell with its position, mass and volume packed: the neighbours within h of a particle are then rows
// of 7 cells along x, each one contiguous run (h/3 was quicker than h/2 and h/4, measured)
static constexpr int CELLS_PER_CUTOFF = 3;

void FixSPHRegularise::bin(int nall, double *lo, int *cells)
{
  double **x = atom->x;
  const double *rho = atom->rho, *rmass = atom->rmass, *mass = atom->mass;
  const int *type = atom->type;
  const double width = cutoff / CELLS_PER_CUTOFF;
  double hi[3];
  for (int d = 0; d < 3; d++) lo[d] = hi[d] = nall ? x[0][d] : 0.0;
  for (int i = 0; i < nall; i++)
    for (int d = 0; d < 3; d++) {
      if (!std::isfinite(x[i][d])) error->one(FLERR, "fix sph/regularise: a particle's position is not finite (a blow-up)");
      lo[d] = std::min(lo[d], x[i][d]);
      hi[d] = std::max(hi[d], x[i][d]);
    }
  for (int d = 0; d < 3; d++) cells[d] = std::max(1, static_cast<int>((hi[d] - lo[d]) / width));
  const size_t ncells = static_cast<size_t>(cells[0]) * cells[1] * cells[2];
  std::vector<int> cell_of(nall);
  cell_start.assign(ncells + 1, 0);
  for (int i = 0; i < nall; i++) {
    int c[3];
    for (int d = 0; d < 3; d++) c[d] = std::min(cells[d] - 1, static_cast<int>((x[i][d] - lo[d]) / width));
    cell_of[i] = (c[2] * cells[1] + c[1]) * cells[0] + c[0];
    cell_start[cell_of[i] + 1]++;
  }
  for (size_t c = 0; c < ncells; c++) cell_start[c + 1] += cell_start[c];
  std::vector<int> fill(cell_start.begin(), cell_start.end() - 1);
  order.resize(nall);
  sorted.resize(5 * static_cast<size_t>(nall));
  for (int i = 0; i < nall; i++) {
    const int k = fill[cell_of[i]]++;
    order[k] = i;
    const double m = rmass ? rmass[i] : mass[type[i]];
    double *packed = &sorted[5 * static_cast<size_t>(k)];
    packed[0] = x[i][0];
    packed[1] = x[i][1];
    packed[2] = x[i][2];
    packed[3] = m;
    packed[4] = m / rho[i];
  }
}

void FixSPHRegularise::regularise()
{
  if (update->ntimestep == last_step) return;    // a run's set-up repeats the step the run before ended on
  const double start = MPI_Wtime();
  const int nlocal = atom->nlocal, nall = nlocal + atom->nghost;
  double **x = atom->x;
  double *rho = atom->rho;
  const int *mask = atom->mask;

  double lo[3];
  int cells[3];
  bin(nall, lo, cells);
  new_rho.assign(nlocal, 0.0);
  moves.assign(3 * static_cast<size_t>(nlocal), 0.0);
  const double h2 = cutoff * cutoff, gradient_scale = LUCY_GRADIENT / std::pow(cutoff, 5);

  // each pair once (a half stencil: the rows ahead in z and y, and along its own row the particles after
  // it), both particles' sums taken from it where they are targets: the fix's own particles on this rank
  const double width = cutoff / CELLS_PER_CUTOFF;
  target.assign(nall, 0);
  for (int k = 0; k < nall; k++) {
    const int i = order[k];
    target[k] = i < nlocal && ((density != NONE && (mask[i] & groupbit)) || (shifting && (mask[i] & shift_groupbit)));
  }
  sums.assign(5 * static_cast<size_t>(nall), 0.0);    // sum m_j W_ij, sum V_j W_ij, sum V_j (1 - q)^2 (x_i - x_j)
  for (int k = 0; k < nall; k++) {
    const double *own = &sorted[5 * static_cast<size_t>(k)];
    double *mine = &sums[5 * static_cast<size_t>(k)];
    if (target[k]) {    // itself, at q = 0
      mine[0] += own[3];
      mine[1] += own[4];
    }
    int c[3];
    for (int d = 0; d < 3; d++) c[d] = std::min(cells[d] - 1, static_cast<int>((own[d] - lo[d]) / width));
    const int x_first = std::max(0, c[0] - CELLS_PER_CUTOFF), x_last = std::min(cells[0] - 1, c[0] + CELLS_PER_CUTOFF);
    for (int kz = c[2]; kz <= std::min(cells[2] - 1, c[2] + CELLS_PER_CUTOFF); kz++)
      for (int ky = kz == c[2] ? c[1] : std::max(0, c[1] - CELLS_PER_CUTOFF); ky <= std::min(cells[1] - 1, c[1] + CELLS_PER_CUTOFF); ky++) {
        const int row = (kz * cells[1] + ky) * cells[0];
        const int first = kz == c[2] && ky == c[1] ? k + 1 : cell_start[row + x_first];
        const int last = cell_start[row + x_last + 1];
        for (int m = first; m < last; m++) {
          if (!target[k] && !target[m]) continue;
          const double *other = &sorted[5 * static_cast<size_t>(m)];
          const double dx = own[0] - other[0], dy = own[1] - other[1], dz = own[2] - other[2];
          const double r2 = dx * dx + dy * dy + dz * dz;
          if (r2 > h2) continue;
          const double gap = 1.0 - std::sqrt(r2) / cutoff;
          const double w = (4.0 - 3.0 * gap) * gap * gap * gap;    // (1 + 3q)(1 - q)^3
          const double g2 = gap * gap;
          if (target[k]) {
            const double g = other[4] * g2;
            mine[0] += other[3] * w;
            mine[1] += other[4] * w;
            mine[2] += g * dx;
            mine[3] += g * dy;
            mine[4] += g * dz;
          }
          if (target[m]) {
            double *theirs = &sums[5 * static_cast<size_t>(m)];
            const double g = own[4] * g2;
            theirs[0] += own[3] * w;
            theirs[1] += own[4] * w;
            theirs[2] -= g * dx;
            theirs[3] -= g * dy;
            theirs[4] -= g * dz;
          }
        }
      }
  }
  for (int k = 0; k < nall; k++) {
    if (!target[k]) continue;
    const int i = order[k];
    const bool filtered = density != NONE && (mask[i] & groupbit);
    const bool shifted = shifting && (mask[i] & shift_groupbit);
    const double *total = &sums[5 * static_cast<size_t>(k)], own_mass = sorted[5 * static_cast<size_t>(k) + 3];
    double gradient[3] = {total[2], total[3], total[4]};
    if (filtered)
      new_rho[i] = density == SHEPARD ? total[0] / total[1] : rho0 * total[0] / (own_mass * lattice_sum);
    if (shifted) {
      double size = 0.0;
      for (double &g : gradient) {
        g *= gradient_scale;    // -grad C_i
        size += g * g;
      }
      size = std::sqrt(size);
      const double kept = std::max(size - deadband / cutoff, 0.0) / std::max(size, 1e-300);
      double *move = &moves[3 * static_cast<size_t>(i)], length = 0.0;
      for (int d = 0; d < 3; d++) move[d] = coefficient * h2 * gradient[d] * kept;
      for (const Plane &plane : planes)
        if (x[i][plane.axis] - plane.lo < cutoff || plane.hi - x[i][plane.axis] < cutoff) move[plane.axis] = 0.0;
      for (int d = 0; d < 3; d++) length += move[d] * move[d];
      length = std::sqrt(length);
      if (length > cap)
        for (int d = 0; d < 3; d++) move[d] *= cap / length;
    }
  }
  // every density and move from the state before any of them: assigned only now
  for (int i = 0; i < nlocal; i++) {
    if (density != NONE && (mask[i] & groupbit)) rho[i] = new_rho[i];
    if (shifting && (mask[i] & shift_groupbit))
      for (int d = 0; d < 3; d++) x[i][d] += moves[3 * static_cast<size_t>(i) + d];
  }
  last_step = update->ntimestep;
  calls++;
  seconds += MPI_Wtime() - start;
}
