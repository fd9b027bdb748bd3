#include "bindings.hpp"

namespace swarmfly::py_bindings {

void bind_control(py::module_& /*m*/) {}

}  // namespace swarmfly::py_bindings
