// SPDX-License-Identifier: MIT
// xcheck's particle regularisation of an SPH fluid, every N steps (see fix_sph_regularise.cpp).

#ifndef XCHECK_FIX_SPH_REGULARISE_H
#define XCHECK_FIX_SPH_REGULARISE_H

#include "fix.h"

#include <vector>

namespace LAMMPS_NS {

class FixSPHRegularise : public Fix {
 public:
  FixSPHRegularise(class LAMMPS *, int, char **);
  int setmask() override;
  void init() override;
  void setup(int) override;
  void post_force(int) override;
  double compute_vector(int) override;

 private:
  enum Density { NONE, SHEPARD, SUMMATION };
  struct Plane {
    int axis;
    double lo, hi;
  };

  double cutoff;
  Density density;
  double rho0, lattice_sum;    // summation: rho0 x kernel sum / the perfect lattice's sum
  bool shifting;
  int shift_groupbit;
  double coefficient, cap, deadband;
  std::vector<Plane> planes;    // the shift is kept along these planes within a cutoff of them
  bigint last_step;
  bigint calls;
  double seconds;
  double created;    // MPI_Wtime() when the fix was made

  // every particle, local and ghost, sorted by cell (x fastest): a row of cells along x is one range
  std::vector<int> cell_start, order;
  std::vector<double> sorted;    // x, y, z, m, m / rho of each sorted particle
  std::vector<char> target;     // each sorted particle: one of the fix's own on this rank
  std::vector<double> sums, new_rho, moves;

  void regularise();
  void bin(int nall, double *lo, int *cells);
};

}    // namespace LAMMPS_NS

#endif
