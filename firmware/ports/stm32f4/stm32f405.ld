/*
 * stm32f405.ld - STM32F405RG / netduinoplus2 memory map.
 *
 * Flash 1 MiB at 0x08000000: sectors 0..9 (768 KiB) hold the image, sectors
 * 10 and 11 (128 KiB each, 0x080C0000 and 0x080E0000) are the two parameter
 * storage slots (storage.c). SRAM 128 KiB at 0x20000000; the 64 KiB CCM at
 * 0x10000000 is left free (no DMA can reach it; nothing here needs it).
 *
 * RAM layout: .boot_cfg (8 bytes, never initialised: the rig's QEMU loader
 * writes it, see boot.h), .data, .bss, then a fixed-size .stack. Everything
 * the image uses is inside .data + .bss + .stack, so arm-none-eabi-size's
 * data + bss is the whole RAM footprint (bench/footprint). The stack is
 * 3 KiB; -fstack-usage puts the deepest path (a PARAM_SET answered with a
 * STATUSTEXT, plus an interrupt with FPU context) at ~1.9 KiB.
 */
ENTRY(Reset_Handler)

STACK_SIZE = DEFINED(__stack_size__) ? __stack_size__ : 0x0C00;

MEMORY
{
  FLASH   (rx)  : ORIGIN = 0x08000000, LENGTH = 768K
  STORAGE (r)   : ORIGIN = 0x080C0000, LENGTH = 256K
  RAM     (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
  CCM     (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

SECTIONS
{
  .isr_vector : ALIGN(4)
  {
    KEEP(*(.isr_vector))
  } > FLASH

  .text : ALIGN(4)
  {
    *(.text .text.*)
    *(.rodata .rodata.*)
    . = ALIGN(4);
  } > FLASH

  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  .boot_cfg (NOLOAD) : ALIGN(4)
  {
    KEEP(*(.boot_cfg))
  } > RAM

  .data : ALIGN(4)
  {
    _sdata = .;
    *(.data .data.*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH
  _sidata = LOADADDR(.data);

  .bss (NOLOAD) : ALIGN(4)
  {
    _sbss = .;
    *(.bss .bss.*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM

  .stack (NOLOAD) : ALIGN(8)
  {
    _sstack = .;
    . = . + STACK_SIZE;
    . = ALIGN(8);
    _estack = .;
  } > RAM

  _storage_start = ORIGIN(STORAGE);

  /DISCARD/ : { *(.ARM.attributes.discard) }
}
