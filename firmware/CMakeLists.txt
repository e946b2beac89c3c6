cmake_minimum_required(VERSION 3.20)
project(pivot_firmware C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# The Python that has pymavlink and cantools (the project's .venv).
set(PIVOT_PYTHON "python3" CACHE FILEPATH "Python with pymavlink and cantools")
option(PIVOT_SANITIZE "Build the C unit tests with ASan and UBSan" ON)

set(PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../protocol)
set(GEN_DIR ${CMAKE_BINARY_DIR}/generated)

# --- code generated from protocol/ (never committed) -------------------------
add_custom_command(
  OUTPUT ${GEN_DIR}/mavlink/pivot/mavlink.h ${GEN_DIR}/can/pivot_can.c ${GEN_DIR}/can/pivot_can.h
  COMMAND ${PIVOT_PYTHON} ${PROTO_DIR}/gen.py c ${GEN_DIR} > /dev/null
  DEPENDS ${PROTO_DIR}/pivot.xml ${PROTO_DIR}/pivot.dbc ${PROTO_DIR}/gen.py
  COMMENT "Generating MAVLink and CAN code from protocol/")
add_custom_target(pivot_generated DEPENDS ${GEN_DIR}/mavlink/pivot/mavlink.h ${GEN_DIR}/can/pivot_can.c)

set(PIVOT_STRICT -Wall -Wextra -Werror -pedantic -Wconversion -Wsign-conversion
                 -Wdouble-promotion -Wfloat-equal -Wshadow -Wstrict-prototypes)

set(CORE_SOURCES
  core/app.c core/app_calibrate.c core/app_steertest.c core/app_mavlink.c core/app_params.c core/app_telemetry.c
  core/failsafe.c core/arc.c core/control.c core/drive.c core/drive_tables.c core/filter.c core/fmt.c
  core/params.c core/pcf.c core/pid.c core/storage.c core/calibrate.c)

# Generated CAN code: its own library, not held to the strict flags.
add_library(pivot_can STATIC ${GEN_DIR}/can/pivot_can.c)
add_dependencies(pivot_can pivot_generated)
target_include_directories(pivot_can SYSTEM PUBLIC ${GEN_DIR}/can)

function(pivot_core_library name kind)
  add_library(${name} ${kind} ${CORE_SOURCES} ${ARGN})
  add_dependencies(${name} pivot_generated)
  target_include_directories(${name} PUBLIC core hal)
  target_include_directories(${name} SYSTEM PUBLIC ${GEN_DIR}/mavlink ${GEN_DIR}/can)
  target_compile_options(${name} PRIVATE ${PIVOT_STRICT})
  target_link_libraries(${name} PUBLIC m)
endfunction()

if(CMAKE_SYSTEM_NAME STREQUAL "Generic")
  # Cortex-M4 build: see ports/stm32f4/CMakeLists.txt
  include(ports/stm32f4/CMakeLists.txt) # paths there resolve from firmware/
  return()
endif()

pivot_core_library(pivot_core STATIC ${GEN_DIR}/can/pivot_can.c)

add_executable(pivot-sitl ports/posix/main.c ports/posix/posix_storage.c)
target_compile_options(pivot-sitl PRIVATE ${PIVOT_STRICT})
target_link_libraries(pivot-sitl PRIVATE pivot_core)
set_target_properties(pivot-sitl PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# The control step in a loop, counted by bench/step_cost under callgrind.
add_executable(bench_step tests/bench_step.c)
target_compile_options(bench_step PRIVATE ${PIVOT_STRICT})
target_link_libraries(bench_step PRIVATE pivot_core)
set_target_properties(bench_step PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# Host shared library for ctypes tests (hypothesis, filterpy vectors) and the
# instruction-count benchmark.
add_library(pivot_host SHARED ${CORE_SOURCES} ${GEN_DIR}/can/pivot_can.c tests/host_api.c
            ports/posix/posix_storage.c)
add_dependencies(pivot_host pivot_generated)
target_include_directories(pivot_host PRIVATE core hal)
target_include_directories(pivot_host SYSTEM PRIVATE ${GEN_DIR}/mavlink ${GEN_DIR}/can)
target_compile_options(pivot_host PRIVATE ${PIVOT_STRICT})
target_link_libraries(pivot_host PRIVATE m)
set_target_properties(pivot_host PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

# --- C unit tests (CTest), under ASan + UBSan ----------------------------------
enable_testing()
set(SAN_FLAGS "")
if(PIVOT_SANITIZE)
  set(SAN_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
endif()
file(GLOB C_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.c)
foreach(src ${C_TESTS})
  get_filename_component(tname ${src} NAME_WE)
  add_executable(${tname} ${src} ${CORE_SOURCES} ${GEN_DIR}/can/pivot_can.c tests/hal_stub.c)
  add_dependencies(${tname} pivot_generated)
  target_include_directories(${tname} PRIVATE core hal tests)
  target_include_directories(${tname} SYSTEM PRIVATE ${GEN_DIR}/mavlink ${GEN_DIR}/can)
  target_compile_options(${tname} PRIVATE ${PIVOT_STRICT} ${SAN_FLAGS})
  target_link_options(${tname} PRIVATE ${SAN_FLAGS})
  target_link_libraries(${tname} PRIVATE m)
  add_test(NAME ${tname} COMMAND ${tname})
endforeach()

# --- libFuzzer targets (clang): cmake -DPIVOT_FUZZ=ON -DCMAKE_C_COMPILER=clang ----
option(PIVOT_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
if(PIVOT_FUZZ)
  set(FUZZ_FLAGS -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -g -O1)
  foreach(target fuzz_mavlink fuzz_can)
    add_executable(${target} tests/fuzz/${target}.c ${CORE_SOURCES} ${GEN_DIR}/can/pivot_can.c
                   tests/hal_stub.c)
    add_dependencies(${target} pivot_generated)
    target_include_directories(${target} PRIVATE core hal tests)
    target_include_directories(${target} SYSTEM PRIVATE ${GEN_DIR}/mavlink ${GEN_DIR}/can)
    target_compile_options(${target} PRIVATE ${PIVOT_STRICT} ${FUZZ_FLAGS})
    target_link_options(${target} PRIVATE ${FUZZ_FLAGS})
    target_link_libraries(${target} PRIVATE m)
  endforeach()
endif()
