# flatrack C core: static library, C++ compile check, unit tests, example, step benchmark.
#
#   cmake -S c -B c/build && cmake --build c/build -j && ctest --test-dir c/build
#   cmake -S c -B c/build-asan -DFTK_SANITIZE=ON   # AddressSanitizer + UndefinedBehaviorSanitizer
cmake_minimum_required(VERSION 3.16)
project(flatrack_core C CXX)

option(FTK_SANITIZE "Build everything with -fsanitize=address,undefined" OFF)
option(FTK_WITH_CXX "Also compile the library sources as C++ (compile check)" ON)

if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Threads REQUIRED)

set(FTK_ROOT ${CMAKE_CURRENT_SOURCE_DIR})
set(FTK_REPO ${CMAKE_CURRENT_SOURCE_DIR}/..)
set(FTK_SOURCES
  ${FTK_ROOT}/src/ftk_controller.c
  ${FTK_ROOT}/src/ftk_trajectory.c
  ${FTK_ROOT}/src/ftk_sim.c
  ${FTK_ROOT}/gen/ftk_superellipse.c)
# -ffp-contract=off: no fused multiply-add, so the arithmetic is that of the Python reference.
set(FTK_C_FLAGS -std=c99 -Wall -Wextra -Wpedantic -Werror -ffp-contract=off)
set(FTK_CXX_FLAGS -std=c++11 -Wall -Wextra -Wpedantic -Werror -ffp-contract=off)
if(CMAKE_C_COMPILER_ID STREQUAL "GNU")
  # GCC's straight-line (SLP) vectoriser packs the step's scalars into pairs and spills them:
  # about 10% more instructions and 2 ns per ftk_step.
  list(APPEND FTK_C_FLAGS -fno-tree-slp-vectorize)
endif()

if(FTK_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

function(ftk_library name)
  add_library(${name} STATIC ${FTK_SOURCES})
  target_include_directories(${name} PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
  target_compile_options(${name} PRIVATE ${FTK_C_FLAGS})
  target_link_libraries(${name} PUBLIC Threads::Threads m)
endfunction()

ftk_library(flatrack)
ftk_library(flatrack_float)
target_compile_definitions(flatrack_float PUBLIC FTK_USE_FLOAT)
ftk_library(flatrack_nothreads)
target_compile_definitions(flatrack_nothreads PRIVATE FTK_NO_THREADS)

if(FTK_WITH_CXX)
  # The same sources compiled as C++ (each wrapped in a .cpp that includes it).
  set(FTK_CXX_SOURCES "")
  foreach(src ${FTK_SOURCES})
    get_filename_component(stem ${src} NAME_WE)
    set(wrapper ${CMAKE_CURRENT_BINARY_DIR}/cxx/${stem}.cpp)
    file(WRITE ${wrapper}.in "#include \"${src}\"\n")
    configure_file(${wrapper}.in ${wrapper} COPYONLY)
    list(APPEND FTK_CXX_SOURCES ${wrapper})
  endforeach()
  add_library(flatrack_cxx STATIC ${FTK_CXX_SOURCES})
  target_include_directories(flatrack_cxx PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
  target_compile_options(flatrack_cxx PRIVATE ${FTK_CXX_FLAGS})
  target_link_libraries(flatrack_cxx PUBLIC Threads::Threads m)
endif()

enable_testing()
set(FTK_VECTORS ${FTK_REPO}/tests/vectors)

foreach(unit controller trajectory sim superellipse)
  add_executable(test_ftk_${unit} ${FTK_ROOT}/tests/test_ftk_${unit}.c)
  target_include_directories(test_ftk_${unit} PRIVATE ${FTK_ROOT}/tests ${FTK_ROOT}/src)
  target_compile_options(test_ftk_${unit} PRIVATE ${FTK_C_FLAGS})
  target_link_libraries(test_ftk_${unit} PRIVATE flatrack)
  add_test(NAME ftk_${unit} COMMAND test_ftk_${unit} ${FTK_VECTORS})
endforeach()

# The float build must work too: the example tracks the circle in single precision.
add_executable(circle_example ${FTK_REPO}/examples/c/01_track_circle.c)
target_compile_options(circle_example PRIVATE ${FTK_C_FLAGS})
target_link_libraries(circle_example PRIVATE flatrack)
add_test(NAME example_circle COMMAND circle_example)
add_executable(circle_example_float ${FTK_REPO}/examples/c/01_track_circle.c)
target_compile_options(circle_example_float PRIVATE ${FTK_C_FLAGS})
target_link_libraries(circle_example_float PRIVATE flatrack_float)
add_test(NAME example_circle_float COMMAND circle_example_float)
add_executable(circle_example_nothreads ${FTK_REPO}/examples/c/01_track_circle.c)
target_compile_options(circle_example_nothreads PRIVATE ${FTK_C_FLAGS})
target_link_libraries(circle_example_nothreads PRIVATE flatrack_nothreads)
add_test(NAME example_circle_nothreads COMMAND circle_example_nothreads)
if(FTK_WITH_CXX)
  # The example (a user program including flatrack.h) compiled as C++ too.
  set(example_cxx ${CMAKE_CURRENT_BINARY_DIR}/cxx/circle_example.cpp)
  file(WRITE ${example_cxx}.in "#include \"${FTK_REPO}/examples/c/01_track_circle.c\"\n")
  configure_file(${example_cxx}.in ${example_cxx} COPYONLY)
  add_executable(circle_example_cxx ${example_cxx})
  target_compile_options(circle_example_cxx PRIVATE ${FTK_CXX_FLAGS})
  target_link_libraries(circle_example_cxx PRIVATE flatrack_cxx)
  add_test(NAME example_circle_cxx COMMAND circle_example_cxx)
endif()

# The library must not reference the allocator (no malloc, calloc, realloc, free).
add_test(NAME no_malloc
  COMMAND ${CMAKE_COMMAND} -DLIB=$<TARGET_FILE:flatrack> -DNM=${CMAKE_NM} -P ${FTK_ROOT}/tests/check_no_malloc.cmake)
add_test(NAME no_malloc_float
  COMMAND ${CMAKE_COMMAND} -DLIB=$<TARGET_FILE:flatrack_float> -DNM=${CMAKE_NM} -P ${FTK_ROOT}/tests/check_no_malloc.cmake)

# Controller-step benchmark (run by bench/run.py, not by ctest).
if(EXISTS ${FTK_REPO}/bench/c/bench_step.c)
  add_executable(bench_step ${FTK_REPO}/bench/c/bench_step.c)
  target_include_directories(bench_step PRIVATE ${FTK_ROOT}/src)
  target_compile_options(bench_step PRIVATE -std=c99 -O2 -Wall -Wextra -ffp-contract=off)
  target_link_libraries(bench_step PRIVATE flatrack)
endif()
