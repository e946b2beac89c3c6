/*
 * semihost.h - Arm semihosting (BKPT 0xAB) for the bench image only: QEMU
 * with `-semihosting-config enable=on,target=native` prints and exits. On a
 * board without a debugger BKPT faults: the firmware image never calls it.
 */
#ifndef PIVOT_SEMIHOST_H
#define PIVOT_SEMIHOST_H

#include <stdint.h>

void semihost_write0(const char *s);
void semihost_exit(uint32_t code) __attribute__((noreturn));

#endif
