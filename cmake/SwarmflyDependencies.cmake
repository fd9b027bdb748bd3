# Find Eigen and Ceres; a missing one stops with the Debian package that provides it.
find_package(Eigen3 3.3 NO_MODULE QUIET)
if(NOT TARGET Eigen3::Eigen)
  message(FATAL_ERROR "Eigen 3 not found: install it with `apt-get install libeigen3-dev` "
                      "(or set Eigen3_DIR)")
endif()
if(Eigen3_VERSION VERSION_LESS 3.4)
  message(WARNING "swarmfly is tested with Eigen 3.4; found ${Eigen3_VERSION}")
endif()

find_package(Ceres QUIET)
if(NOT TARGET Ceres::ceres)
  message(FATAL_ERROR "Ceres Solver not found: install it with `apt-get install libceres-dev` "
                      "(or set Ceres_DIR)")
endif()
message(STATUS "swarmfly: Eigen ${Eigen3_VERSION}, Ceres ${Ceres_VERSION}")
