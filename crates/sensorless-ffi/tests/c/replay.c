/*
 * Replays recorded board samples through the C ABI, as firmware would call it, and writes every
 * output as the hex of its 32-bit words.
 *
 *   replay SAMPLES OUTPUTS
 *
 * SAMPLES: one step a line, 1 + sizeof(sl_sample_t)/4 hex words: the speed reference (float bits,
 * electrical rad/s) in effect for the step, then the sample's words. OUTPUTS: one step a line, the
 * status of sl_drive_step as a decimal, then the output's words.
 *
 * It also measures the stack: before sl_drive_init and again before the steps it paints a region
 * below its own frame with a pattern, and afterwards finds the deepest byte that was overwritten
 * (the embedded stack-painting technique). On stdout:
 *
 *   steps N run_steps M stack_init_bytes A stack_step_bytes B
 *
 * Steps taken in the run phase (the phase before the step, known from the previous output) go through
 * replay_step_run, the others through replay_step_startup, so that a profiler (callgrind) can count
 * each group's instructions: see scripts/footprint.sh.
 */
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sensorless.h"

#define SAMPLE_WORDS (sizeof(sl_sample_t) / 4)
#define OUTPUT_WORDS (sizeof(sl_output_t) / 4)
_Static_assert(sizeof(sl_sample_t) % 4 == 0, "sl_sample_t is made of 32-bit words");
_Static_assert(sizeof(sl_output_t) % 4 == 0, "sl_output_t is made of 32-bit words");

/* Bytes painted below the caller's frame, and the pattern. */
#define PAINT_BYTES (64 * 1024)
#define PATTERN 0xA5u

#define NOINLINE __attribute__((noinline, noclone))

typedef struct {
    float speed_ref;
    sl_sample_t sample;
} step_input_t;

typedef struct {
    int status;
    sl_output_t output;
} step_result_t;

/* The drive, where firmware would keep it: static storage, zeroed until sl_drive_init. */
static sl_drive_t drive;

/* The painted region [paint_low, paint_high), as addresses (it lies in a frame that has returned). */
static uintptr_t paint_low, paint_high;

static unsigned long run_steps, startup_steps;

/* Paints the PAINT_BYTES below the caller's frame: this function's frame is where the caller's next
 * calls put theirs. Volatile stores, so the painting cannot be optimised away. */
NOINLINE static void paint_stack(void) {
    volatile unsigned char region[PAINT_BYTES];
    for (size_t i = 0; i < PAINT_BYTES; i++) {
        region[i] = PATTERN;
    }
    paint_low = (uintptr_t)&region[0];
    paint_high = (uintptr_t)&region[PAINT_BYTES];
}

/* Bytes of the painted region overwritten since paint_stack, counted from its top down to the deepest
 * overwritten byte; PAINT_BYTES or more means the region was too small. */
NOINLINE static size_t stack_high_water(void) {
    volatile const unsigned char *p = (volatile const unsigned char *)paint_low;
    size_t untouched = 0;
    while (untouched < PAINT_BYTES && p[untouched] == PATTERN) {
        untouched++;
    }
    return PAINT_BYTES - untouched;
}

NOINLINE int replay_step_run(const sl_sample_t *sample, sl_output_t *out) {
    int status = sl_drive_step(&drive, sample, out);
    run_steps++;
    return status;
}

NOINLINE int replay_step_startup(const sl_sample_t *sample, sl_output_t *out) {
    int status = sl_drive_step(&drive, sample, out);
    startup_steps++;
    return status;
}

static void *checked_malloc(size_t n) {
    void *p = malloc(n);
    if (p == NULL) {
        fprintf(stderr, "out of memory\n");
        exit(2);
    }
    return p;
}

/* Reads every step of SAMPLES; returns their number. */
static size_t read_samples(const char *path, step_input_t **steps) {
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        perror(path);
        exit(2);
    }
    size_t n = 0, capacity = 1024;
    *steps = checked_malloc(capacity * sizeof **steps);
    for (;;) {
        uint32_t words[1 + SAMPLE_WORDS];
        size_t got = 0;
        while (got < 1 + SAMPLE_WORDS && fscanf(f, "%" SCNx32, &words[got]) == 1) {
            got++;
        }
        if (got == 0) {
            break;
        }
        if (got != 1 + SAMPLE_WORDS) {
            fprintf(stderr, "%s: step %zu has %zu words, not %zu\n", path, n, got, 1 + SAMPLE_WORDS);
            exit(2);
        }
        if (n == capacity) {
            capacity *= 2;
            *steps = realloc(*steps, capacity * sizeof **steps);
            if (*steps == NULL) {
                fprintf(stderr, "out of memory\n");
                exit(2);
            }
        }
        memcpy(&(*steps)[n].speed_ref, &words[0], 4);
        memcpy(&(*steps)[n].sample, &words[1], sizeof(sl_sample_t));
        n++;
    }
    fclose(f);
    return n;
}

static void write_results(const char *path, const step_result_t *results, size_t n) {
    FILE *f = fopen(path, "w");
    if (f == NULL) {
        perror(path);
        exit(2);
    }
    for (size_t k = 0; k < n; k++) {
        uint32_t words[OUTPUT_WORDS];
        memcpy(words, &results[k].output, sizeof words);
        fprintf(f, "%d", results[k].status);
        for (size_t w = 0; w < OUTPUT_WORDS; w++) {
            fprintf(f, " %08" PRIx32, words[w]);
        }
        fputc('\n', f);
    }
    if (fclose(f) != 0) {
        perror(path);
        exit(2);
    }
}

/* Initialises the drive; returns the stack it took (bytes). */
NOINLINE static size_t init_drive(void) {
    sl_settings_t settings;
    if (sl_settings_default(&settings) != SL_OK) {
        fprintf(stderr, "sl_settings_default failed\n");
        exit(1);
    }
    paint_stack();
    int status = sl_drive_init(&drive, &settings);
    size_t used = stack_high_water();
    if (status != SL_OK) {
        const char *field = sl_drive_rejected_field(&drive);
        fprintf(stderr, "sl_drive_init: %d (%s)\n", status, field != NULL ? field : "?");
        exit(1);
    }
    return used;
}

/* The replay proper: only sl_drive_set_speed_reference and the step wrappers run between the
 * painting and the measurement, so the high-water mark is theirs. */
NOINLINE static size_t run(const step_input_t *steps, step_result_t *results, size_t n) {
    uint32_t phase = SL_PHASE_DETECT;
    paint_stack();
    for (size_t k = 0; k < n; k++) {
        sl_drive_set_speed_reference(&drive, steps[k].speed_ref);
        step_result_t *r = &results[k];
        r->status = phase == SL_PHASE_RUN ? replay_step_run(&steps[k].sample, &r->output)
                                          : replay_step_startup(&steps[k].sample, &r->output);
        if (r->status == SL_OK) {
            phase = r->output.phase;
        }
    }
    return stack_high_water();
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s SAMPLES OUTPUTS\n", argv[0]);
        return 2;
    }
    if (sl_abi_version() != SL_ABI_VERSION) {
        fprintf(stderr, "library ABI %" PRIu32 ", header ABI %d\n", sl_abi_version(), SL_ABI_VERSION);
        return 1;
    }
    step_input_t *steps;
    size_t n = read_samples(argv[1], &steps);
    step_result_t *results = checked_malloc((n ? n : 1) * sizeof *results);
    memset(results, 0, (n ? n : 1) * sizeof *results);

    size_t stack_init = init_drive();
    size_t stack_step = run(steps, results, n);

    write_results(argv[2], results, n);
    printf("steps %zu run_steps %lu stack_init_bytes %zu stack_step_bytes %zu\n", n, run_steps, stack_init,
           stack_step);
    free(steps);
    free(results);
    return 0;
}
