/* Standalone driver of LLVMFuzzerTestOneInput for gcc (no libFuzzer, no AFL++ on this machine).
 *
 *   build/fuzz-codec ITERATIONS [VECTORS_FOLDER [SEED]]
 *
 * Each iteration is, from a seeded xorshift64* PRNG, either random bytes (0–300 of them, biased towards
 * the sync bytes so frames start often) or a vector of VECTORS_FOLDER/{frames,to-board,to-host}.hex
 * (or several concatenated) mutated 1–8 times: bit flips, random bytes, inserted/deleted bytes, a
 * length or CRC byte changed, splices. Deterministic for a seed; prints the iteration count at the end.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "iob_codec.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define MAX_VECTORS 1024
#define MAX_BYTES 1024

static uint8_t corpus[MAX_VECTORS][IOB_MAX_FRAME * 3];
static size_t corpus_len[MAX_VECTORS], corpus_n;
static uint64_t rng_state;

static uint64_t next(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ull;
}

static size_t below(size_t n) { return n ? (size_t)(next() % n) : 0; }

static uint8_t random_byte(void)
{
    uint64_t r = next();
    switch (r % 8u) {
    case 0: return IOB_SYNC1;
    case 1: return IOB_SYNC2;
    default: return (uint8_t)(r >> 8);
    }
}

static void load(const char *folder, const char *stem)
{
    char path[512], line[1024];
    FILE *f;
    snprintf(path, sizeof path, "%s/%s.hex", folder, stem);
    if (!(f = fopen(path, "r"))) {
        fprintf(stderr, "fuzz-codec: cannot open %s\n", path);
        exit(2);
    }
    while (corpus_n < MAX_VECTORS && fgets(line, sizeof line, f)) {
        size_t n = 0;
        unsigned int byte;
        while (n < sizeof corpus[0] && sscanf(line + 2 * n, "%2x", &byte) == 1) corpus[corpus_n][n++] = (uint8_t)byte;
        corpus_len[corpus_n++] = n;
    }
    fclose(f);
}

/* Apply one random mutation to buf[0, *len). */
static void mutate(uint8_t *buf, size_t *len)
{
    size_t at = below(*len + 1);
    switch (next() % 7u) {
    case 0:
        if (*len) buf[below(*len)] ^= (uint8_t)(1u << (next() % 8u));
        break;
    case 1:
        if (*len) buf[below(*len)] = random_byte();
        break;
    case 2: /* insert */
        if (*len < MAX_BYTES) {
            memmove(buf + at + 1, buf + at, *len - at);
            buf[at] = random_byte();
            ++*len;
        }
        break;
    case 3: /* delete */
        if (*len && at < *len) {
            memmove(buf + at, buf + at + 1, *len - at - 1);
            --*len;
        }
        break;
    case 4: /* the length byte of a frame */
        if (*len > 3) buf[3] = (uint8_t)(next() % 3u == 0 ? 65u + below(191) : below(65));
        break;
    case 5: /* truncate */
        *len = at;
        break;
    default: { /* splice another vector in */
        size_t k = below(corpus_n), n = corpus_len[k];
        if (*len + n <= MAX_BYTES) {
            memmove(buf + at + n, buf + at, *len - at);
            memcpy(buf + at, corpus[k], n);
            *len += n;
        }
    }
    }
}

int main(int argc, char **argv)
{
    static uint8_t buf[MAX_BYTES];
    unsigned long iterations, i, random_inputs = 0, mutated = 0;
    unsigned long long seed;
    const char *folder = argc > 2 ? argv[2] : "vectors";
    if (argc < 2 || (iterations = strtoul(argv[1], NULL, 10)) == 0) {
        fputs("usage: fuzz-codec ITERATIONS [VECTORS_FOLDER [SEED]]\n", stderr);
        return 2;
    }
    seed = argc > 3 ? strtoull(argv[3], NULL, 10) : 15u;
    rng_state = seed ? seed : 1u; /* xorshift needs a nonzero state */
    load(folder, "frames");
    load(folder, "to-board");
    load(folder, "to-host");
    for (i = 0; i < iterations; i++) {
        size_t len = 0, k;
        if (next() % 4u == 0) {
            len = below(301);
            for (k = 0; k < len; k++) buf[k] = random_byte();
            random_inputs++;
        } else {
            size_t pick = below(corpus_n), m = 1 + below(8);
            memcpy(buf, corpus[pick], corpus_len[pick]);
            len = corpus_len[pick];
            while (m--) mutate(buf, &len);
            mutated++;
        }
        LLVMFuzzerTestOneInput(buf, len);
    }
    printf("fuzz-codec: %lu iterations (%lu random, %lu mutated from %lu vectors), seed %llu, every property held\n",
           iterations, random_inputs, mutated, (unsigned long)corpus_n, seed);
    return 0;
}
