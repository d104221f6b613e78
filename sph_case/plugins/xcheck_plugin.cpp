// SPDX-License-Identifier: MIT
// Registers xcheck's LAMMPS styles when a deck says `plugin load <this library>` (the PLUGIN package).
// LAMMPS_VERSION comes from the build (sph_case/plugin.py: the wheel's version); the registration record is the one the LAMMPS manual's "Writing plugins" page describes.

#include "lammps.h"

#include "fix_sph_regularise.h"

using namespace LAMMPS_NS;

extern "C" {
typedef void *(lammpsplugin_factory1)(void *);
typedef void *(lammpsplugin_factory2)(void *, int, char **);

typedef struct {
  const char *version;
  const char *style;
  const char *name;
  const char *info;
  const char *author;
  union {
    lammpsplugin_factory1 *v1;
    lammpsplugin_factory2 *v2;
  } creator;
  void *handle;
} lammpsplugin_t;

typedef void (*lammpsplugin_regfunc)(lammpsplugin_t *, void *);
}

static Fix *sph_regularise_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSPHRegularise(lmp, argc, argv);
}

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  auto register_plugin = (lammpsplugin_regfunc) regfunc;
  lammpsplugin_t plugin;
  plugin.version = LAMMPS_VERSION;
  plugin.style = "fix";
  plugin.name = "sph/regularise";
  plugin.info = "xcheck: SPH density filter (Shepard, summation) and Fickian shift every N steps";
  plugin.author = "the xcheck developers";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &sph_regularise_creator;
  plugin.handle = handle;
  (*register_plugin)(&plugin, lmp);
}
