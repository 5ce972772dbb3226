# flatrack C core: the core library (no threads), the batch library (POSIX threads), C++ compile
# check, unit tests, example, step benchmark.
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
# The core (flatrack): everything but the batch simulator; no threads, no allocator, no I/O.
set(FTK_SOURCES
  ${FTK_ROOT}/src/ftk_controller.c
  ${FTK_ROOT}/src/ftk_trajectory.c
  ${FTK_ROOT}/src/ftk_sim.c
  ${FTK_ROOT}/src/ftk_status.c
  ${FTK_ROOT}/src/ftk_observer.c
  ${FTK_ROOT}/src/ftk_estimators.c
  ${FTK_ROOT}/src/ftk_sensing.c
  ${FTK_ROOT}/src/ftk_continuous.c
  ${FTK_ROOT}/src/ftk_peers.c
  ${FTK_ROOT}/src/ftk_mppi.c
  ${FTK_ROOT}/gen/ftk_superellipse.c)
# The batch simulator (flatrack_batch): ftk_simulate_batch on POSIX threads, linked to the core.
set(FTK_BATCH_SOURCES ${FTK_ROOT}/src/ftk_batch.c)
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

# ftk_library(core batch): the core library and the batch library linked to it.
function(ftk_library core batch)
  add_library(${core} STATIC ${FTK_SOURCES})
  target_include_directories(${core} PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
  target_compile_options(${core} PRIVATE ${FTK_C_FLAGS})
  target_link_libraries(${core} PUBLIC m)
  add_library(${batch} STATIC ${FTK_BATCH_SOURCES})
  target_include_directories(${batch} PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
  target_compile_options(${batch} PRIVATE ${FTK_C_FLAGS})
  target_link_libraries(${batch} PUBLIC ${core} Threads::Threads)
endfunction()

ftk_library(flatrack flatrack_batch)
ftk_library(flatrack_float flatrack_batch_float)
target_compile_definitions(flatrack_float PUBLIC FTK_USE_FLOAT)
# The batch without threads (every block on the calling thread), on the double core.
add_library(flatrack_batch_nothreads STATIC ${FTK_BATCH_SOURCES})
target_include_directories(flatrack_batch_nothreads PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
target_compile_options(flatrack_batch_nothreads PRIVATE ${FTK_C_FLAGS})
target_compile_definitions(flatrack_batch_nothreads PRIVATE FTK_NO_THREADS)
target_link_libraries(flatrack_batch_nothreads PUBLIC flatrack)

if(FTK_WITH_CXX)
  # The same sources compiled as C++ (each wrapped in a .cpp that includes it).
  function(ftk_cxx_wrappers out)
    set(wrappers "")
    foreach(src ${ARGN})
      get_filename_component(stem ${src} NAME_WE)
      set(wrapper ${CMAKE_CURRENT_BINARY_DIR}/cxx/${stem}.cpp)
      file(WRITE ${wrapper}.in "#include \"${src}\"\n")
      configure_file(${wrapper}.in ${wrapper} COPYONLY)
      list(APPEND wrappers ${wrapper})
    endforeach()
    set(${out} ${wrappers} PARENT_SCOPE)
  endfunction()
  ftk_cxx_wrappers(FTK_CXX_SOURCES ${FTK_SOURCES})
  ftk_cxx_wrappers(FTK_BATCH_CXX_SOURCES ${FTK_BATCH_SOURCES})
  add_library(flatrack_cxx STATIC ${FTK_CXX_SOURCES})
  target_include_directories(flatrack_cxx PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
  target_compile_options(flatrack_cxx PRIVATE ${FTK_CXX_FLAGS})
  target_link_libraries(flatrack_cxx PUBLIC m)
  add_library(flatrack_batch_cxx STATIC ${FTK_BATCH_CXX_SOURCES})
  target_include_directories(flatrack_batch_cxx PUBLIC ${FTK_ROOT}/include PRIVATE ${FTK_ROOT}/src)
  target_compile_options(flatrack_batch_cxx PRIVATE ${FTK_CXX_FLAGS})
  target_link_libraries(flatrack_batch_cxx PUBLIC flatrack_cxx Threads::Threads)
endif()

enable_testing()
set(FTK_VECTORS ${FTK_REPO}/tests/vectors)

# One test per source file, on the double core (the batch test on the batch library).
function(ftk_unit_test name source lib)
  add_executable(${name} ${FTK_ROOT}/tests/${source})
  target_include_directories(${name} PRIVATE ${FTK_ROOT}/tests ${FTK_ROOT}/src)
  target_compile_options(${name} PRIVATE ${FTK_C_FLAGS})
  target_link_libraries(${name} PRIVATE ${lib})
  string(REGEX REPLACE "^test_" "" test_name ${name})
  add_test(NAME ${test_name} COMMAND ${name} ${FTK_VECTORS})
endfunction()
foreach(unit controller trajectory sim status superellipse observer estimators sensing continuous peers mppi)
  ftk_unit_test(test_ftk_${unit} test_ftk_${unit}.c flatrack)
endforeach()
ftk_unit_test(test_ftk_batch test_ftk_batch.c flatrack_batch)
# What a failed call leaves in its outputs, for every function of both headers (the batch too).
ftk_unit_test(test_ftk_contract test_ftk_contract.c flatrack_batch)
ftk_unit_test(test_ftk_batch_nothreads test_ftk_batch.c flatrack_batch_nothreads)
# FTK_ABI_CHECK() agrees in the float build, and detects a program whose ftk_real is not the
# library's (a float program linked to the double library; it calls no function taking ftk_real).
ftk_unit_test(test_ftk_status_float test_ftk_status.c flatrack_float)
ftk_unit_test(test_ftk_status_mismatch test_ftk_status.c flatrack)
target_compile_definitions(test_ftk_status_mismatch PRIVATE FTK_USE_FLOAT FTK_TEST_ABI_MISMATCH)

# The float build must work too: the example tracks the circle in single precision.
add_executable(circle_example ${FTK_REPO}/examples/c/01_track_circle.c)
target_compile_options(circle_example PRIVATE ${FTK_C_FLAGS})
target_link_libraries(circle_example PRIVATE flatrack)
add_test(NAME example_circle COMMAND circle_example)
add_executable(circle_example_float ${FTK_REPO}/examples/c/01_track_circle.c)
target_compile_options(circle_example_float PRIVATE ${FTK_C_FLAGS})
target_link_libraries(circle_example_float PRIVATE flatrack_float)
add_test(NAME example_circle_float COMMAND circle_example_float)
if(FTK_WITH_CXX)
  # The example (a user program including flatrack.h) compiled as C++ too.
  set(example_cxx ${CMAKE_CURRENT_BINARY_DIR}/cxx/circle_example.cpp)
  file(WRITE ${example_cxx}.in "#include \"${FTK_REPO}/examples/c/01_track_circle.c\"\n")
  configure_file(${example_cxx}.in ${example_cxx} COPYONLY)
  add_executable(circle_example_cxx ${example_cxx})
  target_compile_options(circle_example_cxx PRIVATE ${FTK_CXX_FLAGS})
  target_link_libraries(circle_example_cxx PRIVATE flatrack_cxx)
  add_test(NAME example_circle_cxx COMMAND circle_example_cxx)
  # The microcontroller header stands alone (firmware includes only it), in C++ too.
  set(header_cxx ${CMAKE_CURRENT_BINARY_DIR}/cxx/controller_api_alone.cpp)
  file(WRITE ${header_cxx}.in "#include \"ftk_controller_api.h\"\nint main() { ftk_config c; return ftk_config_default(&c, 1, 1) == FTK_OK && FTK_ABI_CHECK() == FTK_OK ? 0 : 1; }\n")
  configure_file(${header_cxx}.in ${header_cxx} COPYONLY)
  add_executable(controller_api_alone_cxx ${header_cxx})
  target_compile_options(controller_api_alone_cxx PRIVATE ${FTK_CXX_FLAGS})
  target_link_libraries(controller_api_alone_cxx PRIVATE flatrack_cxx)
  add_test(NAME controller_api_alone_cxx COMMAND controller_api_alone_cxx)
endif()

# The libraries must not reference the allocator (no malloc, calloc, realloc, free), and the
# core no thread function (pthread_*); the batch library must (a check that the check sees them).
set(FTK_ALLOCATOR "malloc|calloc|realloc|free|aligned_alloc|posix_memalign|_Znwm|_Znam|_ZdlPv|_ZdaPv")
foreach(lib flatrack flatrack_float flatrack_batch)
  add_test(NAME no_malloc_${lib}
    COMMAND ${CMAKE_COMMAND} -DLIB=$<TARGET_FILE:${lib}> -DNM=${CMAKE_NM} -DWHAT=allocator
            "-DSYMBOLS=${FTK_ALLOCATOR}" -P ${FTK_ROOT}/tests/check_no_symbols.cmake)
endforeach()
foreach(lib flatrack flatrack_float flatrack_batch_nothreads)
  add_test(NAME no_pthread_${lib}
    COMMAND ${CMAKE_COMMAND} -DLIB=$<TARGET_FILE:${lib}> -DNM=${CMAKE_NM} -DWHAT=threads
            "-DSYMBOLS=pthread_[A-Za-z0-9_]*" -P ${FTK_ROOT}/tests/check_no_symbols.cmake)
endforeach()
add_test(NAME batch_references_pthread
  COMMAND ${CMAKE_COMMAND} -DLIB=$<TARGET_FILE:flatrack_batch> -DNM=${CMAKE_NM} -DWHAT=threads
          "-DSYMBOLS=pthread_create" -P ${FTK_ROOT}/tests/check_no_symbols.cmake)
set_tests_properties(batch_references_pthread PROPERTIES PASS_REGULAR_EXPRESSION "references the threads:[^a-z]+pthread_create")

# Controller-step benchmark (run by bench/run.py, not by ctest).
if(EXISTS ${FTK_REPO}/bench/c/bench_step.c)
  add_executable(bench_step ${FTK_REPO}/bench/c/bench_step.c)
  target_include_directories(bench_step PRIVATE ${FTK_ROOT}/src)
  target_compile_options(bench_step PRIVATE -std=c99 -O2 -Wall -Wextra -ffp-contract=off)
  target_link_libraries(bench_step PRIVATE flatrack)
endif()
# Sensor-loop batch benchmark (run by bench/bench_speed.py, not by ctest).
if(EXISTS ${FTK_REPO}/bench/c/bench_sensing.c)
  add_executable(bench_sensing ${FTK_REPO}/bench/c/bench_sensing.c)
  target_compile_options(bench_sensing PRIVATE -std=c99 -O2 -Wall -Wextra -ffp-contract=off)
  target_link_libraries(bench_sensing PRIVATE flatrack_batch)
endif()
