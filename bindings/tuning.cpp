#include "bindings.hpp"

namespace swarmfly::py_bindings {

void bind_tuning(py::module_& /*m*/) {}

}  // namespace swarmfly::py_bindings
