/*
 * storage.c - the HAL's parameter storage in flash: slot s (0, 1) is the
 * first HAL_STORAGE_SLOT_SIZE bytes of sector 10 + s (128 KiB each, at
 * 0x080C0000 and 0x080E0000; the linker script keeps the image out of them).
 *
 * Erase and program go through the flash interface with bounded waits, and
 * every erase and write is read back: a result that does not match returns
 * HAL_EIO, never a silent success. Erasing a 128 KiB sector stalls the CPU
 * for up to ~2 s on a real chip (code runs from the same bank): the core
 * saves on PARAM_SET, so set parameters while the robot is idle.
 *
 * Under QEMU 7.2 (g_boot.emulated: its RCC reads all-zero) the netduinoplus2
 * flash is ROM and the flash interface is not modelled: erase and program
 * would do nothing (and be reported as HAL_EIO by the read-back). There the
 * two slots live in RAM instead, with flash semantics (erase sets 0xFF,
 * programming can only clear bits): parameters persist for the life of the
 * QEMU process, as pivot-sitl's in-memory storage does, and a restarted QEMU
 * boots with empty storage (defaults, reported as a param fault).
 */
#include <stdbool.h>

#include "boot.h"
#include "hal.h"
#include "stm32f4.h"

#define SECTOR_FIRST 10u
#define SECTOR_BASE(s) (0x080C0000u + 0x20000u * (s))
#define ERASE_WAIT_LOOPS 100000000u /* > 4 s at 168 MHz; the datasheet max is 2 s */
#define PROGRAM_WAIT_LOOPS 100000u  /* > 16 us per byte; typical 16 us at x8 */

_Static_assert(HAL_STORAGE_SLOTS == 2u, "storage.c maps two slots on sectors 10 and 11");
_Static_assert(HAL_STORAGE_SLOT_SIZE <= 0x20000u, "a slot must fit in its sector");

static int check(uint32_t slot, uint32_t offset, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || offset > HAL_STORAGE_SLOT_SIZE ||
        len > HAL_STORAGE_SLOT_SIZE - offset) {
        return HAL_ERANGE;
    }
    return HAL_OK;
}

/* QEMU: the slots in RAM, erased at boot (see above). */
static uint8_t g_emulated[HAL_STORAGE_SLOTS][HAL_STORAGE_SLOT_SIZE];
static bool g_emulated_ready;

static uint8_t *emulated(uint32_t slot)
{
    if (!g_emulated_ready) {
        for (uint32_t s = 0; s < HAL_STORAGE_SLOTS; s++) {
            for (uint32_t i = 0; i < HAL_STORAGE_SLOT_SIZE; i++) {
                g_emulated[s][i] = 0xFFu;
            }
        }
        g_emulated_ready = true;
    }
    return g_emulated[slot];
}

static const volatile uint8_t *slot_ptr(uint32_t slot, uint32_t offset)
{
    if (g_boot.emulated) {
        return emulated(slot) + offset;
    }
    return (const volatile uint8_t *)(uintptr_t)(SECTOR_BASE(slot) + offset);
}

int hal_storage_read(uint32_t slot, uint32_t offset, void *buf, size_t len)
{
    if (check(slot, offset, len) != HAL_OK) {
        return HAL_ERANGE;
    }
    const volatile uint8_t *src = slot_ptr(slot, offset);
    uint8_t *dst = buf;
    for (size_t i = 0; i < len; i++) {
        dst[i] = src[i];
    }
    return HAL_OK;
}

static bool wait_idle(uint32_t loops)
{
    for (uint32_t i = 0; i < loops; i++) {
        if ((FLASH_SR & FLASH_SR_BSY) == 0u) {
            return true;
        }
    }
    return false;
}

static void unlock(void)
{
    if ((FLASH_CR & FLASH_CR_LOCK) != 0u) {
        FLASH_KEYR = FLASH_KEY1;
        FLASH_KEYR = FLASH_KEY2;
    }
    FLASH_SR = FLASH_SR_EOP | FLASH_SR_ERRORS; /* clear stale flags (write 1) */
}

static void lock(void)
{
    FLASH_CR = FLASH_CR_LOCK;
    /* the data cache may hold the old contents */
    FLASH_ACR &= ~FLASH_ACR_DCEN;
    FLASH_ACR |= FLASH_ACR_DCRST;
    FLASH_ACR &= ~FLASH_ACR_DCRST;
    FLASH_ACR |= FLASH_ACR_DCEN;
}

int hal_storage_erase(uint32_t slot)
{
    if (slot >= HAL_STORAGE_SLOTS) {
        return HAL_ERANGE;
    }
    if (g_boot.emulated) {
        uint8_t *p = emulated(slot);
        for (uint32_t i = 0; i < HAL_STORAGE_SLOT_SIZE; i++) {
            p[i] = 0xFFu;
        }
        return HAL_OK;
    }
    int rc = HAL_OK;
    unlock();
    if (!wait_idle(PROGRAM_WAIT_LOOPS)) {
        rc = HAL_EIO;
    } else {
        FLASH_CR = FLASH_CR_SER | ((SECTOR_FIRST + slot) << FLASH_CR_SNB_SHIFT) | FLASH_CR_PSIZE_X8;
        FLASH_CR |= FLASH_CR_STRT;
        if (!wait_idle(ERASE_WAIT_LOOPS) || (FLASH_SR & FLASH_SR_ERRORS) != 0u) {
            rc = HAL_EIO;
        }
    }
    lock();
    /* read back the slot (the rest of the sector is not ours to check) */
    const volatile uint8_t *p = slot_ptr(slot, 0u);
    for (uint32_t i = 0; rc == HAL_OK && i < HAL_STORAGE_SLOT_SIZE; i++) {
        if (p[i] != 0xFFu) {
            rc = HAL_EIO;
        }
    }
    return rc;
}

int hal_storage_write(uint32_t slot, uint32_t offset, const void *buf, size_t len)
{
    if (check(slot, offset, len) != HAL_OK) {
        return HAL_ERANGE;
    }
    const uint8_t *src = buf;
    if (g_boot.emulated) {
        uint8_t *e = emulated(slot) + offset;
        int erc = HAL_OK;
        for (size_t i = 0; i < len; i++) {
            e[i] &= src[i]; /* programming clears bits only, as flash does */
            if (e[i] != src[i]) {
                erc = HAL_EIO; /* written over without an erase */
            }
        }
        return erc;
    }
    volatile uint8_t *dst = (volatile uint8_t *)(uintptr_t)(SECTOR_BASE(slot) + offset);
    int rc = HAL_OK;
    unlock();
    FLASH_CR = FLASH_CR_PG | FLASH_CR_PSIZE_X8;
    for (size_t i = 0; i < len && rc == HAL_OK; i++) {
        dst[i] = src[i];
        __asm__ volatile("dsb" ::: "memory");
        if (!wait_idle(PROGRAM_WAIT_LOOPS) || (FLASH_SR & FLASH_SR_ERRORS) != 0u) {
            rc = HAL_EIO;
        }
    }
    lock();
    for (size_t i = 0; rc == HAL_OK && i < len; i++) {
        if (dst[i] != src[i]) {
            rc = HAL_EIO;
        }
    }
    return rc;
}
