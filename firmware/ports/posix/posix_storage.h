/*
 * posix_storage.h - the HAL's parameter storage on a file (or in memory when
 * no file is given): HAL_STORAGE_SLOTS slots of HAL_STORAGE_SLOT_SIZE bytes.
 */
#ifndef PIVOT_POSIX_STORAGE_H
#define PIVOT_POSIX_STORAGE_H

/* Open (creating, 0xFF-filled) the storage file; NULL keeps it in memory.
 * Returns 0, or -1 after printing why. */
int posix_storage_open(const char *path);

#endif
