# STM32F405 (Cortex-M4F) images; include()d by firmware/CMakeLists.txt when
# the toolchain file (toolchain-arm-none-eabi.cmake) sets CMAKE_SYSTEM_NAME
# Generic. Outputs in the build folder:
#   pivot-m4.elf / .bin        the firmware, CAN link on USART2 (QEMU, rig)
#   pivot-m4-bxcan.elf / .bin  the same with the bxCAN driver (PIVOT_BXCAN=ON)
#   pivot-m4-bench.elf         bench/step_cost_m4's control-step loop
option(PIVOT_BXCAN "Also build the image with the bxCAN driver (real boards)" ON)

set(M4_DIR ${CMAKE_CURRENT_LIST_DIR})
# The ABI flags again (the toolchain file has them too): a -DCMAKE_C_FLAGS=...
# on the command line replaces CMAKE_C_FLAGS_INIT, never these.
set(M4_CPU -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard)
set(PIVOT_M4_OPT "-Os" CACHE STRING "Optimisation level of the M4 images (the issue: -Os)")
set(M4_OPT ${M4_CPU} ${PIVOT_M4_OPT} -ffunction-sections -fdata-sections -fno-common -fno-math-errno)
# (-flto, -Os and the section flags at link time: LTO code generation runs there.)
set(M4_LINK ${M4_CPU} -flto ${PIVOT_M4_OPT} -ffunction-sections -fdata-sections -nostartfiles --specs=nano.specs -T${M4_DIR}/stm32f405.ld -Wl,--gc-sections
            -Wl,--print-memory-usage)

# The core, compiled for the M4 (newlib's MAVLink default on a bare-metal
# target: MAVLINK_COMM_NUM_BUFFERS 4 = APP_MAV_CHANNELS).
pivot_core_library(pivot_core_m4 STATIC ${GEN_DIR}/can/pivot_can.c)
target_compile_options(pivot_core_m4 PRIVATE ${M4_OPT})
# The app's files (split by job, app_internal.h) get link-time optimisation
# on the M4: -Os inlines their one-caller functions into app_step again, as it
# did when they were one app.c, so the split costs neither flash nor cycles.
# The control code is compiled as before (its step cost stays exactly as it
# was; LTO over it changes its inlining and costs ~8 % in control_step).
set(M4_LTO -flto -ffat-lto-objects)
set_source_files_properties(core/app.c core/app_calibrate.c core/app_steertest.c core/app_mavlink.c core/app_params.c
                            core/app_telemetry.c core/failsafe.c
                            PROPERTIES COMPILE_OPTIONS "${M4_LTO}")

function(pivot_m4_image name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${M4_DIR})
  target_compile_options(${name} PRIVATE ${PIVOT_STRICT} ${M4_OPT})
  target_link_libraries(${name} PRIVATE pivot_core_m4)
  target_link_options(${name} PRIVATE ${M4_LINK} -Wl,-Map=${CMAKE_BINARY_DIR}/${name}.map)
  set_target_properties(${name} PROPERTIES SUFFIX ".elf"
                        RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}
                        LINK_DEPENDS ${M4_DIR}/stm32f405.ld)
  add_custom_command(TARGET ${name} POST_BUILD
    COMMAND ${CMAKE_OBJCOPY} -O binary $<TARGET_FILE:${name}> ${CMAKE_BINARY_DIR}/${name}.bin
    COMMAND ${CMAKE_SIZE} $<TARGET_FILE:${name}>
    COMMENT "${name}.bin")
endfunction()

set(M4_COMMON ${M4_DIR}/startup.c ${M4_DIR}/uart.c ${M4_DIR}/storage.c)

pivot_m4_image(pivot-m4 ${M4_COMMON} ${M4_DIR}/main.c ${M4_DIR}/canlink_uart.c)

if(PIVOT_BXCAN)
  pivot_m4_image(pivot-m4-bxcan ${M4_COMMON} ${M4_DIR}/main.c ${M4_DIR}/canlink_bxcan.c)
endif()

pivot_m4_image(pivot-m4-bench ${M4_DIR}/startup.c ${M4_DIR}/storage.c ${M4_DIR}/bench_main.c
               ${M4_DIR}/semihost.c)
