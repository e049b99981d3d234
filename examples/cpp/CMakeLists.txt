# A C++ program linking the gantry_tau C library through its CMake package.
#
#   gtau build-c --geometry geometry/gantry_tau.toml --out build/c-library/gantry_tau
#   cmake -S examples/cpp -B build/cpp -DCMAKE_PREFIX_PATH=$PWD/build/c-library/gantry_tau
#   cmake --build build/cpp
#
# inverse_dynamics links the shared library (gantry_tau::gantry3), inverse_dynamics_static the
# static one (gantry_tau::gantry3_static); both run the same source.
cmake_minimum_required(VERSION 3.16)
project(gantry_tau_example LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(gantry_tau REQUIRED COMPONENTS gantry3)
message(STATUS "gantry_tau ${gantry_tau_VERSION} from ${gantry_tau_DIR}: geometry ${gantry_tau_GEOMETRY} "
               "(${gantry_tau_GEOMETRY_FILE}, sha256 ${gantry_tau_GEOMETRY_SHA256})")

add_executable(inverse_dynamics inverse_dynamics.cpp)
target_link_libraries(inverse_dynamics PRIVATE gantry_tau::gantry3)

add_executable(inverse_dynamics_static inverse_dynamics.cpp)
target_link_libraries(inverse_dynamics_static PRIVATE gantry_tau::gantry3_static)

foreach(target inverse_dynamics inverse_dynamics_static)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(${target} PRIVATE -Wall -Wextra -pedantic)
  endif()
endforeach()
