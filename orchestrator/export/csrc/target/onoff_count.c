/* The instruction counter of the emulated target (onoff_cosim.orchestrator.export.target),
 * compiled for this machine: unicorn calls onoff_count_block at the start of every block of
 * the image it executes. A block's Thumb-2 instructions are counted from its first halfword,
 * in the image's own code: a halfword whose top five bits are 0b11101, 0b11110 or 0b11111
 * begins a 32-bit instruction, any other a 16-bit one (Arm ARM, A5.1). Counted in C, the
 * hook costs a few nanoseconds a block instead of a Python call's microseconds. */
#include <stdint.h>

typedef struct {
    uint64_t base, length;      /* the code's address on the target and its length in bytes */
    const uint8_t *code;        /* a copy of it */
    const uint8_t *kind;        /* per halfword: what the block starting there belongs to (< 4) */
    uint64_t counts[4];         /* instructions executed, by kind */
    uint64_t outside;           /* blocks that began outside the code (none expected) */
    uint64_t limit;             /* stop once kinds 0 and 1 exceed it; 0: never */
    int (*stop)(void *uc);      /* unicorn's uc_emu_stop */
    int32_t stopped;
} onoff_counter;

void onoff_count_block(void *uc, uint64_t address, uint32_t size, void *data) {
    onoff_counter *c = (onoff_counter *)data;
    uint64_t at, end, n = 0;
    if (address < c->base || address + size > c->base + c->length) {
        c->outside++;
        return;
    }
    at = address - c->base;
    end = at + size;
    while (at + 1 < end) {
        at += (c->code[at + 1] >> 3) >= 0x1D ? 4 : 2;
        n++;
    }
    c->counts[c->kind[(address - c->base) / 2] & 3] += n;
    if (c->limit && !c->stopped && c->counts[0] + c->counts[1] > c->limit) {
        c->stopped = 1;
        c->stop(uc);
    }
}
