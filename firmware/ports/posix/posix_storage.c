#define _GNU_SOURCE
#include "posix_storage.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "hal.h"

#define STORAGE_BYTES (HAL_STORAGE_SLOTS * HAL_STORAGE_SLOT_SIZE)

static int g_fd = -1;
static unsigned char g_mem[STORAGE_BYTES];

int posix_storage_open(const char *path)
{
    memset(g_mem, 0xFF, sizeof g_mem);
    if (path == NULL) {
        return 0;
    }
    g_fd = open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (g_fd < 0) {
        fprintf(stderr, "pivot-sitl: error: --params %s: %s\n", path, strerror(errno));
        return -1;
    }
    struct stat st;
    if (fstat(g_fd, &st) == 0 && st.st_size < (off_t)STORAGE_BYTES) {
        /* extend with erased bytes, keeping what is there */
        for (off_t o = st.st_size; o < (off_t)STORAGE_BYTES; o++) {
            const unsigned char ff = 0xFF;
            if (pwrite(g_fd, &ff, 1, o) != 1) {
                fprintf(stderr, "pivot-sitl: error: --params %s: %s\n", path, strerror(errno));
                return -1;
            }
        }
    }
    return 0;
}

static int check(uint32_t slot, uint32_t offset, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || offset > HAL_STORAGE_SLOT_SIZE ||
        len > HAL_STORAGE_SLOT_SIZE - offset) {
        return HAL_ERANGE;
    }
    return HAL_OK;
}

int hal_storage_read(uint32_t slot, uint32_t offset, void *buf, size_t len)
{
    if (check(slot, offset, len) != HAL_OK) {
        return HAL_ERANGE;
    }
    const off_t at = (off_t)slot * HAL_STORAGE_SLOT_SIZE + offset;
    if (g_fd < 0) {
        memcpy(buf, &g_mem[at], len);
        return HAL_OK;
    }
    return pread(g_fd, buf, len, at) == (ssize_t)len ? HAL_OK : HAL_EIO;
}

int hal_storage_write(uint32_t slot, uint32_t offset, const void *buf, size_t len)
{
    if (check(slot, offset, len) != HAL_OK) {
        return HAL_ERANGE;
    }
    const off_t at = (off_t)slot * HAL_STORAGE_SLOT_SIZE + offset;
    if (g_fd < 0) {
        memcpy(&g_mem[at], buf, len);
        return HAL_OK;
    }
    if (pwrite(g_fd, buf, len, at) != (ssize_t)len) {
        return HAL_EIO;
    }
    return fdatasync(g_fd) == 0 ? HAL_OK : HAL_EIO;
}

int hal_storage_erase(uint32_t slot)
{
    unsigned char ff[HAL_STORAGE_SLOT_SIZE];
    memset(ff, 0xFF, sizeof ff);
    return hal_storage_write(slot, 0, ff, sizeof ff);
}
