/*
 * sensorless.h — C ABI of the sensorless PMSM drive core (sensorless-ffi).
 *
 * One drive (f32): an EKF speed/position estimator, field-oriented control with a dq PI current
 * loop, a standstill pulse test for the initial rotor position, protection and a restart policy.
 * Build the static library with `cargo build --release -p sensorless-ffi`; see docs/c-api.md.
 *
 * Usage:
 *   - at start-up: sl_settings_default(&s), change what your motor and board need, then
 *     sl_drive_init(&drive, &s) into storage you own (no heap);
 *   - in the PWM interrupt, every sample_time: fill an sl_sample_t from the ADC, call
 *     sl_drive_step(&drive, &sample, &out) and apply out.command;
 *   - read out.phase, out.event, out.fault and the telemetry, or sl_drive_phase / sl_drive_fault_code.
 *
 * Rules:
 *   - Every function checks its pointers: SL_ERR_NULL for NULL, SL_ERR_MISALIGNED for a pointer
 *     not aligned for its type. Functions returning int return SL_OK (0) or a negative SL_ERR_*,
 *     except those documented to return a non-negative value on success.
 *   - sl_drive_t storage must be zeroed (a static) or have been passed to sl_drive_init before any
 *     other call on it. Zeroed or rejected storage is refused with SL_ERR_NOT_INITIALISED.
 *   - Calls on one drive must not run concurrently: call everything from the PWM interrupt, or mask
 *     it around calls from other contexts (e.g. keep the speed reference in a volatile variable and
 *     pass it with sl_drive_set_speed_reference from the interrupt, just before sl_drive_step).
 *   - Nothing allocates, nothing blocks, nothing panics.
 *
 * Units: SI (V, A, ohm, H, Wb, s, kg m^2). Angles and speeds are electrical: theta in rad,
 * omega in rad/s = mechanical rpm * 2*pi/60 * pole_pairs.
 *
 * Needs C11 (_Alignas) or a C99 compiler that accepts _Alignas as an extension (gcc, clang).
 */
#ifndef SENSORLESS_H
#define SENSORLESS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#define SL_ALIGNAS(n) alignas(n)
#else
#define SL_ALIGNAS(n) _Alignas(n)
#endif

/* ABI version of this header; sl_abi_version() returns the library's. */
#define SL_ABI_VERSION 3

/* ---- Status codes (returned by the int functions) ---------------------------------------------- */

#define SL_OK 0
/* A pointer argument was NULL. */
#define SL_ERR_NULL (-1)
/* A pointer argument was not aligned for its type. */
#define SL_ERR_MISALIGNED (-2)
/* The storage holds no drive: never initialised, or sl_drive_init rejected a setting. */
#define SL_ERR_NOT_INITIALISED (-3)
/* sl_drive_init rejected a setting; sl_drive_rejected_field names it. */
#define SL_ERR_SETTING (-4)
/* A code in sl_sample_t names nothing, or a float argument is out of range (NaN, infinite). */
#define SL_ERR_ARGUMENT (-5)
/* The drive's phase does not allow the operation. */
#define SL_ERR_PHASE (-6)

/* ---- Commands (sl_output_t.command) ------------------------------------------------------------ */

/* Turn all six gates off (the power stage's fault input is active). Zero: a zeroed output is safe. */
#define SL_COMMAND_DISABLE 0
/* Hold duty_a, duty_b, duty_c (upper-switch duties in [0, 1]) for the coming period. */
#define SL_COMMAND_DUTIES 1
/* A current controller that decides switch states itself; not issued by this ABI's PI controller. */
#define SL_COMMAND_SWITCHING 2
/* Apply switch state pulse_vector from zero current for pulse_duration, sample the phase currents
 * at its end, bring the current back to zero within pulse_decay_timeout, then call sl_drive_step
 * with the answer (pulse_status). A step without an answer repeats the request. */
#define SL_COMMAND_PULSE 3
/* The pulse test or the motion check is over: keep the gates off, restart the PWM carrier, and call
 * sl_drive_step at its next sampling instant (the pulses left the carrier anywhere in its period). */
#define SL_COMMAND_RESYNC 4
/* Short the winding (all lower switches on) from zero current for pulse_duration, sample the phase
 * currents at its end, turn the gates off until the current has decayed (within
 * pulse_decay_timeout), then call sl_drive_step with the answer, as for SL_COMMAND_PULSE
 * (pulse_vector is 0). The motion check before every start: a turning rotor drives current. */
#define SL_COMMAND_SHORT 5

/* ---- Phases (sl_output_t.phase, sl_drive_phase) ------------------------------------------------ */

/* Standstill initial-position test (voltage pulses). */
#define SL_PHASE_DETECT 0
/* Standstill resistance measurement (not configured through this ABI: never entered). */
#define SL_PHASE_COMMISSION 1
/* The angle is known; the next step seeds the estimator and already runs the loop. */
#define SL_PHASE_SEED 2
/* Closed-loop sensorless speed control. */
#define SL_PHASE_RUN 3
/* Stopped, gates off (zero voltage without the catch); the drive restarts by itself when the restart
 * policy allows. */
#define SL_PHASE_FAULT 4
/* Before any pulse test: short-circuit checks of whether the rotor turns, and the braking of one too
 * slow to catch. */
#define SL_PHASE_CATCH 5
/* The alignment start in place of the pulse test, on a motor without saliency (not configured through
 * this ABI). */
#define SL_PHASE_ALIGN 6

/* ---- Events (sl_output_t.event; at most one per step) ----------------------------------------- */

#define SL_EVENT_NONE 0
/* The pulse test finished (whatever its verdict). */
#define SL_EVENT_DETECTED 1
/* The resistance measurement finished (not configured through this ABI). */
#define SL_EVENT_COMMISSIONED 2
/* The estimator was seeded at the detected (or given) angle. */
#define SL_EVENT_SEEDED 3
/* The drive left the fault phase; the next step begins a new start (motion check or pulse test). */
#define SL_EVENT_RESTARTED 4
/* The motion check found what the rotor does (at rest, turning: caught, or too slow to read). */
#define SL_EVENT_MOTION 5
/* The alignment start finished (not configured through this ABI). */
#define SL_EVENT_ALIGNED 6

/* ---- Faults (sl_output_t.fault, .active_fault, sl_drive_fault_code; names: sl_fault_name) ----- */

#define SL_FAULT_NONE 0
/* A measured phase current above the overcurrent limit. */
#define SL_FAULT_OVERCURRENT 1
/* The estimator's mean NIS over its window above nis_limit: it no longer explains the currents. */
#define SL_FAULT_DIVERGENCE 2
/* The pulse test could not decide the magnet polarity (too little saturation). */
#define SL_FAULT_AMBIGUOUS_POLARITY 3
/* The pulse test failed: no response, too little saliency, a current out of range, a failed pulse. */
#define SL_FAULT_DETECTION 4
/* A non-finite current, or a DC-link voltage or dt that is not finite and positive. */
#define SL_FAULT_INVALID_SAMPLE 5
/* The estimator refused a sample. */
#define SL_FAULT_ESTIMATOR 6
/* The current controller refused an input. */
#define SL_FAULT_CONTROLLER 7
/* The standstill resistance measurement failed (not configured through this ABI). */
#define SL_FAULT_RESISTANCE_MEASUREMENT 8
/* The power stage's fault input (gate-driver trip) was active. */
#define SL_FAULT_HARDWARE_TRIP 9
/* A phase current read at its sensor's full scale: treated as an overcurrent. */
#define SL_FAULT_SENSOR_CLIPPED 10
/* A current sensor plausibility check failed (phase sum, stuck channel, offset at speed). */
#define SL_FAULT_SENSOR 11
/* One phase carries no current while the others do: an open winding or a lost connection. */
#define SL_FAULT_OPEN_PHASE 12
/* The DC link below min_dc_voltage. */
#define SL_FAULT_UNDERVOLTAGE 13
/* The DC link above max_dc_voltage. */
#define SL_FAULT_OVERVOLTAGE 14
/* The torque at its limit and the speed moving away from the reference: more load than the drive
 * can hold. */
#define SL_FAULT_OVERLOAD 15
/* The torque at its limit with the rotor stopped. */
#define SL_FAULT_STALL 16
/* The board could not short the winding or bring the current back after a short (motion check). */
#define SL_FAULT_CATCH 17

/* ---- Pulse answers (sl_sample_t.pulse_status, .pulse_failure) --------------------------------- */

/* No answer in this sample. */
#define SL_PULSE_NONE 0
/* The pulse was applied: pulse_peak_a/b/c and pulse_decay_time are given. */
#define SL_PULSE_APPLIED 1
/* The pulse could not be applied or the current did not decay: pulse_failure says why. */
#define SL_PULSE_FAILED 2

/* The power stage tripped its own overcurrent protection during the pulse. */
#define SL_PROBE_OVERCURRENT 1
/* The current did not decay to zero within pulse_decay_timeout. */
#define SL_PROBE_DECAY_TIMEOUT 2
/* A gate driver, ADC or other hardware fault. */
#define SL_PROBE_HARDWARE 3
/* The board cannot produce the requested pulse. */
#define SL_PROBE_INVALID_REQUEST 4
/* Anything else. */
#define SL_PROBE_OTHER 5

/* ---- Current strategies (sl_settings_t.current_strategy) -------------------------------------- */

/* id = 0: torque linear in the current. */
#define SL_STRATEGY_ZERO_D 0
/* Maximum torque per ampere: uses the reluctance torque of the salient motor. */
#define SL_STRATEGY_MTPA 1

/* ---- Drive storage ---------------------------------------------------------------------------- */

/* Bytes and alignment of sl_drive_t: enough for the drive on every target the library builds for
 * (the library does not compile if they are not). */
#define SL_DRIVE_SIZE 2816
#define SL_DRIVE_ALIGN 8

/* Storage of one drive, owned by the caller (a static, a struct member). Opaque: only the library
 * reads or writes it. Zeroed storage holds no drive until sl_drive_init. */
typedef struct {
    SL_ALIGNAS(SL_DRIVE_ALIGN) unsigned char opaque[SL_DRIVE_SIZE];
} sl_drive_t;

/* ---- Settings --------------------------------------------------------------------------------- */

/* The drive's settings. Start from sl_settings_default (the built-in motor: Table III of Chbeb et
 * al. 2009, 316 V link, 500 us period) and change what your motor and board need. What is not here
 * is the core's tuning: the EKF's process noise, the pulse test's vectors and thresholds, the sensor
 * plausibility, overload and stall checks. The pulse test is told which axis has the larger
 * inductance from ld and lq. */
typedef struct {
    /* Motor: pole pairs np (>= 1). */
    uint32_t pole_pairs;
    /* Motor: stator phase resistance Rs (ohm). */
    float rs;
    /* Motor: d-axis (magnet axis) inductance Ld (H). */
    float ld;
    /* Motor: q-axis inductance Lq (H). */
    float lq;
    /* Motor: magnet flux linkage psi_f (Wb, peak, amplitude-invariant: Kt = 1.5 np psi_f). */
    float psi_f;
    /* Motor: rotor plus load inertia J (kg m^2), for tuning the speed loop. */
    float inertia;
    /* Motor: viscous friction (N m s/rad on the mechanical speed), >= 0. */
    float friction;
    /* Control: period Ts (s) at which sl_drive_step is called; the loops are tuned for it. */
    float sample_time;
    /* Control: nominal DC-link voltage (V) for the controller's clamps; the measured one is used
     * every sample. */
    float dc_voltage;
    /* Control: current limit Im (A, peak phase current) of the speed loop's output. */
    float max_current;
    /* Control: closed-loop bandwidth of the d and q current loops (rad/s). */
    float current_bandwidth;
    /* Control: symmetric-optimum spacing a > 1 of the speed loop (4: 62 degrees phase margin). */
    float speed_spacing;
    /* Control: SL_STRATEGY_ZERO_D or SL_STRATEGY_MTPA. */
    uint32_t current_strategy;
    /* Sensor: current noise (A rms per phase): the EKF's measurement noise and the pulse test's
     * angle uncertainty. */
    float current_noise_rms;
    /* Sensor: current ADC step (A per count), >= 0: its quantisation noise adds to the EKF's. */
    float current_lsb;
    /* Sensor: largest current a channel can read (A); a reading at it counts as clipped. Must be
     * above overcurrent. */
    float current_full_scale;
    /* Limits: phase current (A) above which the drive faults. */
    float overcurrent;
    /* Limits: lowest DC-link voltage (V) the drive runs on. */
    float min_dc_voltage;
    /* Limits: highest DC-link voltage (V) the drive runs on. */
    float max_dc_voltage;
    /* Limits: largest mean NIS over the 40-sample window (a consistent filter averages 2). */
    float nis_limit;
    /* Pulse test: short (non-saturating) pulse (s). */
    float short_pulse;
    /* Pulse test: long (saturating) pulse (s). */
    float long_pulse;
    /* Pulse test: short-pulse sets averaged (1 to 65535). */
    uint32_t short_repeats;
    /* Pulse test: long-pulse sets, each one polarity vote (1 to 65535). */
    uint32_t long_repeats;
    /* Pulse test: longest time the current may take to decay after a pulse (s). */
    float decay_timeout;
    /* Pulse test: read-back phase current (A) above which the test aborts. */
    float pulse_max_current;
    /* Restart: restarts the drive makes by itself after faults (0: a fault is final until
     * sl_drive_restart). */
    uint32_t max_restarts;
    /* Restart: time in the fault phase before a restart (s; at standstill, without the catch). */
    float restart_delay;
    /* Restart: phase current (A) below which the machine held at zero voltage counts as stopped. */
    float standstill_current;
    /* 1: check for a turning rotor before every start and catch it (SL_COMMAND_SHORT), and restart
     * restart_delay after a fault with the gates off; 0: assume a stopped rotor at every start and
     * wait for standstill after a fault. */
    uint32_t catch_enabled;
    /* A negative d current held at low speed (A, 0: none), so that the phase currents stay out of
     * the band where the dead-time compensation cannot tell their sign. */
    float low_speed_current;
    /* Electrical speed (rad/s) at which that current has faded to zero. */
    float low_speed_limit;
    /* Saliency tracking at low speed: the square wave's amplitude on the estimated d axis (V; 0: none,
     * the EKF at every speed). */
    float injection_voltage;
    /* Electrical speed (rad/s) below which the estimate hands back to the injection. */
    float injection_on_below;
    /* Electrical speed (rad/s, above injection_on_below) above which the injection hands over to the
     * EKF. */
    float injection_off_above;
    /* 1: field weakening and MTPV above base speed, on the DC link measured every sample; 0: the MTPA
     * or id = 0 reference at every speed. */
    uint32_t field_weakening;
    /* 1: the EKF also learns Rs, psi_f and the load torque, each where it is observable (7 states);
     * 0: the 4-state EKF on the parameters above as told. */
    uint32_t adaptive;
    /* Top speed of the motor (rpm, mechanical): the adaptive EKF learns Rs below 30 % of it and psi_f
     * above. */
    float max_speed_rpm;
    /* Rated torque (N m): the scale of the adaptive EKF's load-torque state. */
    float rated_torque;
} sl_settings_t;

/* ---- Step input and output -------------------------------------------------------------------- */

/* What the board measured at a sampling instant. */
typedef struct {
    /* Phase currents (A). */
    float i_a;
    float i_b;
    float i_c;
    /* DC-link voltage (V). */
    float dc_voltage;
    /* Time since the previous step (s): sample_time, or the pulse plus its decay after
     * SL_COMMAND_PULSE. */
    float dt;
    /* Non-zero while the power stage's fault input (gate-driver trip) is active. */
    uint32_t fault_input;
    /* The answer to the last SL_COMMAND_PULSE: SL_PULSE_NONE, SL_PULSE_APPLIED or SL_PULSE_FAILED. */
    uint32_t pulse_status;
    /* SL_PULSE_APPLIED: phase currents sampled at the end of the pulse (A). */
    float pulse_peak_a;
    float pulse_peak_b;
    float pulse_peak_c;
    /* SL_PULSE_APPLIED: time the current took to decay after the pulse (s). */
    float pulse_decay_time;
    /* SL_PULSE_FAILED: why (SL_PROBE_*). */
    uint32_t pulse_failure;
} sl_sample_t;

/* What the power stage must do until the next step, and what the drive did. Fields that mean
 * nothing for this step's command are 0; telemetry that is not known is NaN. */
typedef struct {
    /* SL_COMMAND_*. */
    uint32_t command;
    /* SL_COMMAND_DUTIES: upper-switch duties of legs a, b, c, in [0, 1]. */
    float duty_a;
    float duty_b;
    float duty_c;
    /* SL_COMMAND_PULSE: switch state 0bC1C2C3 (bit 2 = leg a upper switch on, bit 1 = b, bit 0 = c). */
    uint32_t pulse_vector;
    /* SL_COMMAND_PULSE: how long to apply it (s). */
    float pulse_duration;
    /* SL_COMMAND_PULSE: longest time the current may take to decay after it (s). */
    float pulse_decay_timeout;
    /* The phase after this step (SL_PHASE_*). */
    uint32_t phase;
    /* What happened at this step (SL_EVENT_*). */
    uint32_t event;
    /* The fault that stopped the drive at this step (SL_FAULT_*); SL_FAULT_NONE at every other step. */
    uint32_t fault;
    /* The fault the drive is stopped by after this step; SL_FAULT_NONE outside the fault phase. */
    uint32_t active_fault;
    /* Estimated electrical angle of the d axis (rad, [0, 2 pi)). */
    float theta;
    /* Estimated electrical speed (rad/s). */
    float omega;
    /* Normalised innovation squared of this sample (NaN when the estimator gave none). */
    float nis;
    /* Measured current, alpha-beta (A). */
    float i_alpha;
    float i_beta;
    /* Measured current in the estimated rotor frame (A). */
    float i_d;
    float i_q;
    /* Current reference in the rotor frame (A). */
    float i_d_ref;
    float i_q_ref;
    /* Mean alpha-beta voltage commanded for the coming period (V; NaN when not known now). */
    float v_alpha;
    float v_beta;
} sl_output_t;

/* ---- Functions -------------------------------------------------------------------------------- */

/* The library's ABI version; compare it with SL_ABI_VERSION at start-up. */
uint32_t sl_abi_version(void);

/* Fills *out with the built-in motor's settings. */
int sl_settings_default(sl_settings_t *out);

/* Builds a drive with *settings into *drive (whatever it held). Returns SL_ERR_SETTING when a
 * setting is rejected: the storage then holds no drive, and sl_drive_rejected_field names the field.
 * Uses a few KiB of stack (call it at start-up, not from an interrupt). */
int sl_drive_init(sl_drive_t *drive, const sl_settings_t *settings);

/* The name of the sl_settings_t field the last sl_drive_init of *drive rejected ("overcurrent",
 * or "settings" for a controller gain computed from several fields), as a static string; NULL when
 * it succeeded, before any, or for a NULL or misaligned drive. */
const char *sl_drive_rejected_field(const sl_drive_t *drive);

/* One control step, from the PWM interrupt once per sample_time (and once more after each answered
 * pulse): the sample in, the command and status out. On an error *out is not written: turn the
 * gates off. */
int sl_drive_step(sl_drive_t *drive, const sl_sample_t *sample, sl_output_t *out);

/* Sets the speed reference (electrical rad/s) for the following steps. SL_ERR_ARGUMENT if not
 * finite. */
int sl_drive_set_speed_reference(sl_drive_t *drive, float omega);

/* Skips the pulse test: the electrical angle (rad) is known by other means with standard deviation
 * sigma (rad); the drive enters the run phase at standstill. Only before the first pulse
 * (SL_ERR_PHASE after); SL_ERR_ARGUMENT for an angle that is not finite. */
int sl_drive_seed(sl_drive_t *drive, float angle, float sigma);

/* Leaves the fault phase for a new pulse test now, whatever the restart policy says (the caller
 * knows the rotor stands still). SL_ERR_PHASE outside the fault phase. */
int sl_drive_restart(sl_drive_t *drive);

/* The drive's phase (SL_PHASE_*, >= 0), or a negative status. */
int sl_drive_phase(const sl_drive_t *drive);

/* The fault the drive is stopped by (SL_FAULT_*, >= 0; SL_FAULT_NONE outside the fault phase), or a
 * negative status. */
int sl_drive_fault_code(const sl_drive_t *drive);

/* Writes the drive's current fault with its values ("overcurrent: 18.52 A > 18 A"; "none" outside
 * the fault phase) into buf as a NUL-terminated string cut to len - 1 bytes, like snprintf. Returns
 * the length of the whole text (without the NUL), or a negative status. buf may be NULL when len
 * is 0. Formatting numbers costs flash; the linker drops it if the firmware never calls this. */
int sl_drive_fault_describe(const sl_drive_t *drive, char *buf, size_t len);

/* The name of a fault code ("overcurrent", ...; "unknown" for a code that names no fault), as a
 * static string; never NULL. */
const char *sl_fault_name(uint32_t code);

/* Bare-metal builds only (no Rust std): defined by the firmware, called if the library ever panics
 * (it is written not to). Turn the gates off and reset; must not return. */
void sl_panic(void);

#ifdef __cplusplus
}
#endif

#endif /* SENSORLESS_H */
