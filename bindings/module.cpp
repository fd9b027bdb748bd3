#include "bindings.hpp"

#define SWARMFLY_STRINGIFY(x) #x
#define SWARMFLY_MACRO_STRINGIFY(x) SWARMFLY_STRINGIFY(x)

PYBIND11_MODULE(_core, m) {
  m.doc() = "swarmfly C++ core (private: use the swarmfly package, not this module)";
  namespace sb = swarmfly::py_bindings;
  sb::bind_filters(m);
  sb::bind_control(m);
  sb::bind_mrse(m);
  sb::bind_velocity(m);
  sb::bind_tuning(m);
  sb::bind_stack(m);
  sb::bind_dynamics(m);
  sb::bind_sim(m);
#ifdef SWARMFLY_VERSION_INFO
  m.attr("__version__") = SWARMFLY_MACRO_STRINGIFY(SWARMFLY_VERSION_INFO);
#else
  m.attr("__version__") = "dev";
#endif
}
