/*
 * A stand-in for the OpenHaptics HD library (libHD.so), for Reprise's tests without hardware.
 *
 * It exports the HD functions the OpenHaptics backend binds, with the prototypes of the SDK's
 * hdDevice.h / hdScheduler.h and the constant values of hdDefines.h, and behaves like the real
 * library where the backend relies on it:
 *   - hdStartScheduler runs the scheduled callbacks on a thread of its own at about 1 kHz
 *     (absolute deadlines, no catch-up after a late tick); hdStopScheduler joins that thread;
 *     hdUnschedule waits for a callback in flight.
 *   - each device is a point mass in millimetres (mass, viscous damping) pushed by the force set
 *     with hdSetDoublev(HD_CURRENT_FORCE) while force output is enabled; or pinned ("held") at a
 *     position and velocity set by the test.
 *   - the error stack is per thread; a force above the nominal maximum raises
 *     HD_EXCEEDED_MAX_FORCE and cuts the motors, like the real device's safety.
 *   - the inkwell switch is a boolean parameter read with hdGetBooleanv, and reads 0 with the
 *     stylus in the inkwell (as the public drivers read it); hdGetIntegerv on a boolean parameter
 *     raises HD_INVALID_INPUT_TYPE.
 *   - each device reports its usable workspace, nominal maximum stiffness and damping, input and
 *     output DOF and one temperature per motor (0 ambient, 1 overheated), with the model's
 *     published figures by default; a test can make any identification parameter missing (an
 *     older device: the call raises HD_INVALID_ENUM).
 *   - without any device added, two named devices exist: "omni" (PHANTOM Omni, inkwell
 *     calibration) and "premium" (PHANTOM Premium 1.5, encoder reset); the default device
 *     (name NULL or "") is the first one.
 *   - an encoder reset (hdUpdateCalibration(HD_CALIBRATION_ENCODER_RESET)) while the scheduler
 *     runs is counted, so a test can check that it happens before the servo loop.
 * Extra exported functions (fakehd_*) configure devices, move them, read what was rendered and
 * inject faults: an error code raised at the end of the next frame, a failing hdInitDevice, a
 * scheduler tick that stalls for some milliseconds.
 *
 * Built by the tests (hal/tests/openhaptics.rs) with: cc -shared -fPIC -O1 -pthread.
 */
#define _GNU_SOURCE
#include <math.h>
#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

typedef unsigned int HHD;
typedef unsigned int HDenum;
typedef unsigned int HDerror;
typedef unsigned int HDCallbackCode;
typedef unsigned long HDSchedulerHandle;
typedef unsigned short HDushort;
typedef unsigned char HDboolean;
typedef int HDint;
typedef double HDdouble;
typedef const char *HDstring;
typedef HDCallbackCode (*HDSchedulerCallback)(void *pUserData);
typedef struct {
    HDerror errorCode;
    int internalErrorCode;
    HHD hHD;
} HDErrorInfo;

#define HD_SUCCESS 0x0000
#define HD_INVALID_ENUM 0x0100
#define HD_INVALID_VALUE 0x0101
#define HD_INVALID_OPERATION 0x0102
#define HD_INVALID_INPUT_TYPE 0x0103
#define HD_BAD_HANDLE 0x0104
#define HD_EXCEEDED_MAX_FORCE 0x0201
#define HD_DEVICE_ALREADY_INITIATED 0x0301
#define HD_COMM_CONFIG_ERROR 0x0303
#define HD_ILLEGAL_BEGIN 0x0400
#define HD_ILLEGAL_END 0x0401
#define HD_SCHEDULER_FULL 0x0501

#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_INKWELL_SWITCH 0x2002
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_VELOCITY 0x2051
#define HD_CURRENT_TRANSFORM 0x2052
#define HD_CURRENT_JOINT_ANGLES 0x2100
#define HD_DEVICE_MODEL_TYPE 0x2501
#define HD_DEVICE_SERIAL_NUMBER 0x2504
#define HD_USABLE_WORKSPACE_DIMENSIONS 0x2551
#define HD_INPUT_DOF 0x2553
#define HD_OUTPUT_DOF 0x2554
#define HD_CALIBRATION_STYLE 0x2555
#define HD_UPDATE_RATE 0x2600
#define HD_NOMINAL_MAX_STIFFNESS 0x2602
#define HD_NOMINAL_MAX_FORCE 0x2603
#define HD_NOMINAL_MAX_CONTINUOUS_FORCE 0x2604
#define HD_MOTOR_TEMPERATURE 0x2605
#define HD_NOMINAL_MAX_DAMPING 0x2609
#define HD_CURRENT_FORCE 0x2700
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_NEEDS_MANUAL_INPUT 0x5002
#define HD_CALIBRATION_ENCODER_RESET (1 << 0)
#define HD_CALIBRATION_AUTO (1 << 1)
#define HD_CALIBRATION_INKWELL (1 << 2)
#define HD_INVALID_HANDLE 0xFFFFFFFFu
#define HD_CALLBACK_DONE 0

#define EXPORT __attribute__((visibility("default")))
#define MAX_DEV 4
#define MAX_CB 16
#define MAX_MISSING 8

typedef struct {
    int used, initialized, force_enabled, hold, in_frame;
    char name[64], model[64], serial[32];
    double max_force, cont_force, mass_kg, damping_ns_per_m;
    int rate_hz, calib_styles, calib_updates, over_max, buttons, inkwell;
    HDenum calib_status;
    double pos[3], vel[3], force[3], joints[3];
    double workspace[6], max_stiffness, max_damping, temperature[6];
    int input_dof, output_dof, resets_while_running;
    HDenum missing[MAX_MISSING];
} Dev;

typedef struct {
    HDSchedulerCallback cb;
    void *data;
    HDSchedulerHandle id;
    int active;
} Cb;

static pthread_mutex_t dev_mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_mutex_t sched_mu = PTHREAD_MUTEX_INITIALIZER;
static Dev devs[MAX_DEV];
static Cb cbs[MAX_CB];
static HDSchedulerHandle next_id = 1;
static pthread_t sched_thread;
static int running;
static int stall_ms;
static unsigned pending_error;
static unsigned pending_init_error;
static long ticks;

static __thread int current = -1;
static __thread HDErrorInfo err_stack[16];
static __thread int err_n;

static void push_error(HDerror code) {
    if (err_n < 16) {
        err_stack[err_n].errorCode = code;
        err_stack[err_n].internalErrorCode = (int)code + 1000;
        err_stack[err_n].hHD = current < 0 ? HD_INVALID_HANDLE : (HHD)current;
        err_n++;
    }
}

static int find(const char *name) {
    for (int i = 0; i < MAX_DEV; i++)
        if (devs[i].used && name && strcmp(devs[i].name, name) == 0) return i;
    return -1;
}

static Dev *cur(void) {
    if (current < 0 || current >= MAX_DEV || !devs[current].initialized) return NULL;
    return &devs[current];
}

static int missing(const Dev *d, HDenum pname) {
    for (int k = 0; k < MAX_MISSING; k++)
        if (d->missing[k] == pname) return 1;
    return 0;
}

static void add_locked(const char *name, const char *model, double max_force, double cont_force, int styles,
                       double mass_kg) {
    for (int i = 0; i < MAX_DEV; i++) {
        if (devs[i].used) continue;
        Dev *d = &devs[i];
        memset(d, 0, sizeof *d);
        d->used = 1;
        strncpy(d->name, name, sizeof d->name - 1);
        strncpy(d->model, model, sizeof d->model - 1);
        strncpy(d->serial, "FAKE-0001", sizeof d->serial - 1);
        d->max_force = max_force;
        d->cont_force = cont_force;
        d->mass_kg = mass_kg > 0 ? mass_kg : 0.1;
        d->damping_ns_per_m = 1.0;
        d->rate_hz = 1000;
        d->calib_styles = styles;
        d->calib_status = HD_CALIBRATION_OK;
        /* The published figures of the model: workspace (mm), stiffness (N/mm), damping (N s/mm). */
        int premium = strstr(model, "Premium") != NULL;
        double half[3] = {80.0, 60.0, 35.0};
        if (premium) {
            half[0] = 190.5;
            half[1] = 133.5;
            half[2] = 95.5;
        }
        for (int k = 0; k < 3; k++) {
            d->workspace[k] = -half[k];
            d->workspace[k + 3] = half[k];
        }
        d->max_stiffness = premium ? 3.5 : 1.02;
        d->max_damping = premium ? 0.03 : 0.005;
        d->input_dof = premium ? 3 : 6;
        d->output_dof = 3;
        return;
    }
}

/* ------------------------------------------------------------------ the HD API */

EXPORT HHD hdInitDevice(HDstring name) {
    pthread_mutex_lock(&dev_mu);
    unsigned fail = __atomic_exchange_n(&pending_init_error, 0u, __ATOMIC_ACQ_REL);
    int any = 0;
    for (int i = 0; i < MAX_DEV; i++) any |= devs[i].used;
    if (!any) {
        add_locked("omni", "PHANTOM Omni", 3.3, 0.88, HD_CALIBRATION_INKWELL, 0.05);
        add_locked("premium", "PHANTOM Premium 1.5", 8.5, 1.4, HD_CALIBRATION_ENCODER_RESET, 0.1);
    }
    int i = -1;
    if (name == NULL || name[0] == '\0') {
        for (int k = 0; k < MAX_DEV && i < 0; k++)
            if (devs[k].used) i = k;
    } else {
        i = find(name);
    }
    HHD h = HD_INVALID_HANDLE;
    if (fail) {
        push_error(fail);
    } else if (i < 0) {
        push_error(HD_COMM_CONFIG_ERROR);
    } else if (devs[i].initialized) {
        push_error(HD_DEVICE_ALREADY_INITIATED);
    } else {
        devs[i].initialized = 1;
        devs[i].force_enabled = 1; /* as the real library: forces on after init */
        current = i;
        h = (HHD)i;
    }
    pthread_mutex_unlock(&dev_mu);
    return h;
}

EXPORT void hdMakeCurrentDevice(HHD h) {
    pthread_mutex_lock(&dev_mu);
    if (h < MAX_DEV && devs[h].initialized) current = (int)h;
    else push_error(HD_BAD_HANDLE);
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdDisableDevice(HHD h) {
    pthread_mutex_lock(&dev_mu);
    if (h < MAX_DEV && devs[h].initialized) {
        devs[h].initialized = 0;
        devs[h].force_enabled = 0;
        memset(devs[h].force, 0, sizeof devs[h].force);
    } else {
        push_error(HD_BAD_HANDLE);
    }
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdBeginFrame(HHD h) {
    pthread_mutex_lock(&dev_mu);
    if (h >= MAX_DEV || !devs[h].initialized) push_error(HD_BAD_HANDLE);
    else if (devs[h].in_frame) push_error(HD_ILLEGAL_BEGIN);
    else {
        devs[h].in_frame = 1;
        current = (int)h;
    }
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdEndFrame(HHD h) {
    pthread_mutex_lock(&dev_mu);
    if (h >= MAX_DEV || !devs[h].initialized) push_error(HD_BAD_HANDLE);
    else if (!devs[h].in_frame) push_error(HD_ILLEGAL_END);
    else devs[h].in_frame = 0;
    unsigned e = __atomic_exchange_n(&pending_error, 0u, __ATOMIC_ACQ_REL);
    if (e) {
        push_error(e);
        if (h < MAX_DEV) {
            devs[h].force_enabled = 0; /* a fault cuts the motors */
            memset(devs[h].force, 0, sizeof devs[h].force);
        }
    }
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdGetDoublev(HDenum pname, HDdouble *out) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) {
        push_error(HD_INVALID_OPERATION);
    } else if (missing(d, pname)) {
        push_error(HD_INVALID_ENUM);
    } else {
        switch (pname) {
        case HD_USABLE_WORKSPACE_DIMENSIONS: memcpy(out, d->workspace, sizeof d->workspace); break;
        case HD_NOMINAL_MAX_STIFFNESS: out[0] = d->max_stiffness; break;
        case HD_NOMINAL_MAX_DAMPING: out[0] = d->max_damping; break;
        case HD_MOTOR_TEMPERATURE:
            for (int k = 0; k < d->output_dof && k < 6; k++) out[k] = d->temperature[k];
            break;
        case HD_CURRENT_POSITION: memcpy(out, d->pos, sizeof d->pos); break;
        case HD_CURRENT_VELOCITY: memcpy(out, d->vel, sizeof d->vel); break;
        case HD_CURRENT_JOINT_ANGLES: memcpy(out, d->joints, sizeof d->joints); break;
        case HD_CURRENT_FORCE: memcpy(out, d->force, sizeof d->force); break;
        case HD_NOMINAL_MAX_FORCE: out[0] = d->max_force; break;
        case HD_NOMINAL_MAX_CONTINUOUS_FORCE: out[0] = d->cont_force; break;
        case HD_CURRENT_TRANSFORM:
            for (int k = 0; k < 16; k++) out[k] = (k % 5 == 0) ? 1.0 : 0.0;
            out[12] = d->pos[0];
            out[13] = d->pos[1];
            out[14] = d->pos[2];
            break;
        default: push_error(HD_INVALID_ENUM);
        }
    }
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdGetIntegerv(HDenum pname, HDint *out) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) {
        push_error(HD_INVALID_OPERATION);
    } else if (missing(d, pname)) {
        push_error(HD_INVALID_ENUM);
    } else {
        switch (pname) {
        case HD_CURRENT_BUTTONS: out[0] = d->buttons; break;
        case HD_CURRENT_INKWELL_SWITCH: push_error(HD_INVALID_INPUT_TYPE); break; /* a boolean */
        case HD_UPDATE_RATE: out[0] = d->rate_hz; break;
        case HD_CALIBRATION_STYLE: out[0] = d->calib_styles; break;
        case HD_INPUT_DOF: out[0] = d->input_dof; break;
        case HD_OUTPUT_DOF: out[0] = d->output_dof; break;
        default: push_error(HD_INVALID_ENUM);
        }
    }
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdGetBooleanv(HDenum pname, HDboolean *out) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) push_error(HD_INVALID_OPERATION);
    else if (missing(d, pname)) push_error(HD_INVALID_ENUM);
    else if (pname == HD_CURRENT_INKWELL_SWITCH) out[0] = d->inkwell ? 0 : 1; /* 0: in the inkwell */
    else push_error(HD_INVALID_ENUM);
    pthread_mutex_unlock(&dev_mu);
}

EXPORT HDstring hdGetString(HDenum pname) {
    static __thread char buf[64];
    const char *r = NULL;
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) push_error(HD_INVALID_OPERATION);
    else if (missing(d, pname)) push_error(HD_INVALID_ENUM);
    else if (pname == HD_DEVICE_MODEL_TYPE) r = d->model;
    else if (pname == HD_DEVICE_SERIAL_NUMBER) r = d->serial;
    else push_error(HD_INVALID_ENUM);
    if (r) {
        strncpy(buf, r, sizeof buf - 1);
        buf[sizeof buf - 1] = '\0';
    }
    pthread_mutex_unlock(&dev_mu);
    return r ? buf : NULL;
}

EXPORT void hdSetDoublev(HDenum pname, const HDdouble *in) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) {
        push_error(HD_INVALID_OPERATION);
    } else if (pname != HD_CURRENT_FORCE) {
        push_error(HD_INVALID_ENUM);
    } else {
        double n = sqrt(in[0] * in[0] + in[1] * in[1] + in[2] * in[2]);
        if (n > d->max_force * (1.0 + 1e-9)) {
            d->over_max++;
            d->force_enabled = 0;
            memset(d->force, 0, sizeof d->force);
            push_error(HD_EXCEEDED_MAX_FORCE);
        } else {
            memcpy(d->force, in, sizeof d->force);
        }
    }
    pthread_mutex_unlock(&dev_mu);
}

static void set_enabled(HDenum cap, int on) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) push_error(HD_INVALID_OPERATION);
    else if (cap != HD_FORCE_OUTPUT) push_error(HD_INVALID_ENUM);
    else {
        d->force_enabled = on;
        if (!on) memset(d->force, 0, sizeof d->force);
    }
    pthread_mutex_unlock(&dev_mu);
}

EXPORT void hdEnable(HDenum cap) { set_enabled(cap, 1); }
EXPORT void hdDisable(HDenum cap) { set_enabled(cap, 0); }

EXPORT HDErrorInfo hdGetError(void) {
    HDErrorInfo e = {HD_SUCCESS, 0, current < 0 ? HD_INVALID_HANDLE : (HHD)current};
    if (err_n > 0) e = err_stack[--err_n];
    return e;
}

EXPORT HDstring hdGetErrorString(HDerror code) { return code == HD_SUCCESS ? "no error" : "fake HD error"; }

EXPORT HDenum hdCheckCalibration(void) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    /* The stylus put in the inkwell turns "needs manual input" into "needs update". */
    if (d && d->calib_status == HD_CALIBRATION_NEEDS_MANUAL_INPUT && (d->calib_styles & HD_CALIBRATION_INKWELL) &&
        d->inkwell)
        d->calib_status = HD_CALIBRATION_NEEDS_UPDATE;
    HDenum r = d ? d->calib_status : HD_CALIBRATION_NEEDS_MANUAL_INPUT;
    if (!d) push_error(HD_INVALID_OPERATION);
    pthread_mutex_unlock(&dev_mu);
    return r;
}

EXPORT void hdUpdateCalibration(HDenum style) {
    pthread_mutex_lock(&dev_mu);
    Dev *d = cur();
    if (!d) {
        push_error(HD_INVALID_OPERATION);
    } else if (!(d->calib_styles & (int)style)) {
        push_error(HD_INVALID_VALUE);
    } else {
        d->calib_updates++;
        if (style == HD_CALIBRATION_ENCODER_RESET && __atomic_load_n(&running, __ATOMIC_ACQUIRE))
            d->resets_while_running++;
        if (d->calib_status == HD_CALIBRATION_NEEDS_UPDATE) d->calib_status = HD_CALIBRATION_OK;
        else if (d->calib_status == HD_CALIBRATION_NEEDS_MANUAL_INPUT) {
            if (style == HD_CALIBRATION_ENCODER_RESET) d->calib_status = HD_CALIBRATION_OK;
        }
    }
    pthread_mutex_unlock(&dev_mu);
}

static void step_physics(double dt) {
    pthread_mutex_lock(&dev_mu);
    for (int i = 0; i < MAX_DEV; i++) {
        Dev *d = &devs[i];
        if (!d->initialized || d->hold) continue;
        for (int k = 0; k < 3; k++) {
            double f = d->force_enabled ? d->force[k] : 0.0;
            double v_mps = d->vel[k] / 1000.0;
            double a_mps2 = (f - d->damping_ns_per_m * v_mps) / d->mass_kg;
            d->vel[k] += a_mps2 * dt * 1000.0;
            d->pos[k] += d->vel[k] * dt;
        }
    }
    pthread_mutex_unlock(&dev_mu);
}

static void sleep_ms(int ms) {
    struct timespec t = {ms / 1000, (long)(ms % 1000) * 1000000L};
    while (nanosleep(&t, &t) != 0) {
    }
}

static void *scheduler_main(void *arg) {
    (void)arg;
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (__atomic_load_n(&running, __ATOMIC_ACQUIRE)) {
        int st = __atomic_exchange_n(&stall_ms, 0, __ATOMIC_ACQ_REL);
        pthread_mutex_lock(&sched_mu);
        if (st > 0) sleep_ms(st); /* a tick that hangs: callbacks do not run meanwhile */
        for (int i = 0; i < MAX_CB; i++) {
            if (!cbs[i].active) continue;
            if (cbs[i].cb(cbs[i].data) == HD_CALLBACK_DONE) cbs[i].active = 0;
        }
        pthread_mutex_unlock(&sched_mu);
        step_physics(0.001);
        __atomic_add_fetch(&ticks, 1, __ATOMIC_RELEASE);
        next.tv_nsec += 1000000L;
        if (next.tv_nsec >= 1000000000L) {
            next.tv_nsec -= 1000000000L;
            next.tv_sec += 1;
        }
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        if (now.tv_sec > next.tv_sec || (now.tv_sec == next.tv_sec && now.tv_nsec > next.tv_nsec)) next = now;
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) != 0) {
        }
    }
    return NULL;
}

EXPORT void hdStartScheduler(void) {
    if (__atomic_load_n(&running, __ATOMIC_ACQUIRE)) return;
    __atomic_store_n(&running, 1, __ATOMIC_RELEASE);
    if (pthread_create(&sched_thread, NULL, scheduler_main, NULL) != 0) {
        __atomic_store_n(&running, 0, __ATOMIC_RELEASE);
        push_error(0x0304 /* HD_TIMER_ERROR */);
    }
}

EXPORT void hdStopScheduler(void) {
    if (!__atomic_load_n(&running, __ATOMIC_ACQUIRE)) return;
    __atomic_store_n(&running, 0, __ATOMIC_RELEASE);
    pthread_join(sched_thread, NULL);
}

EXPORT HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, HDushort priority) {
    (void)priority;
    HDSchedulerHandle id = 0;
    pthread_mutex_lock(&sched_mu);
    for (int i = 0; i < MAX_CB; i++) {
        if (cbs[i].active) continue;
        cbs[i].cb = cb;
        cbs[i].data = data;
        cbs[i].id = id = next_id++;
        cbs[i].active = 1;
        break;
    }
    pthread_mutex_unlock(&sched_mu);
    if (!id) push_error(HD_SCHEDULER_FULL);
    return id;
}

EXPORT void hdUnschedule(HDSchedulerHandle id) {
    int found = 0;
    pthread_mutex_lock(&sched_mu);
    for (int i = 0; i < MAX_CB; i++) {
        if (cbs[i].active && cbs[i].id == id) {
            cbs[i].active = 0;
            found = 1;
        }
    }
    pthread_mutex_unlock(&sched_mu);
    if (!found) push_error(HD_INVALID_OPERATION);
}

/* ------------------------------------------------------------------ test controls */

EXPORT void fakehd_add_device(const char *name, const char *model, double max_force, double cont_force,
                              int calib_styles, double mass_kg) {
    pthread_mutex_lock(&dev_mu);
    add_locked(name, model, max_force, cont_force, calib_styles, mass_kg);
    pthread_mutex_unlock(&dev_mu);
}

#define WITH_DEV(name, body)                                                                                         \
    do {                                                                                                             \
        pthread_mutex_lock(&dev_mu);                                                                                 \
        int i_ = find(name);                                                                                         \
        if (i_ >= 0) {                                                                                               \
            Dev *d = &devs[i_];                                                                                      \
            body;                                                                                                    \
        }                                                                                                            \
        pthread_mutex_unlock(&dev_mu);                                                                               \
    } while (0)

EXPORT void fakehd_set_state(const char *name, const double pos_mm[3], const double vel_mm_s[3], int hold) {
    WITH_DEV(name, {
        memcpy(d->pos, pos_mm, sizeof d->pos);
        memcpy(d->vel, vel_mm_s, sizeof d->vel);
        d->hold = hold;
    });
}

EXPORT void fakehd_get_force(const char *name, double out[3]) {
    memset(out, 0, 3 * sizeof(double));
    WITH_DEV(name, memcpy(out, d->force, sizeof d->force));
}

EXPORT int fakehd_force_enabled(const char *name) {
    int r = -1;
    WITH_DEV(name, r = d->force_enabled && d->initialized);
    return r;
}

EXPORT int fakehd_device_initialized(const char *name) {
    int r = -1;
    WITH_DEV(name, r = d->initialized);
    return r;
}

EXPORT int fakehd_over_max_count(const char *name) {
    int r = -1;
    WITH_DEV(name, r = d->over_max);
    return r;
}

EXPORT void fakehd_set_buttons(const char *name, int buttons, int inkwell) {
    WITH_DEV(name, {
        d->buttons = buttons;
        d->inkwell = inkwell;
    });
}

EXPORT void fakehd_set_joints(const char *name, const double joints[3]) {
    WITH_DEV(name, memcpy(d->joints, joints, sizeof d->joints));
}

EXPORT void fakehd_set_calibration(const char *name, unsigned status) { WITH_DEV(name, d->calib_status = status); }

EXPORT int fakehd_calibration_updates(const char *name) {
    int r = -1;
    WITH_DEV(name, r = d->calib_updates);
    return r;
}

EXPORT int fakehd_resets_while_running(const char *name) {
    int r = -1;
    WITH_DEV(name, r = d->resets_while_running);
    return r;
}

/* Make `pname` unsupported on the device (its get call raises HD_INVALID_ENUM). */
EXPORT void fakehd_set_missing(const char *name, unsigned pname) {
    WITH_DEV(name, {
        for (int k = 0; k < MAX_MISSING; k++) {
            if (d->missing[k] == 0) {
                d->missing[k] = pname;
                break;
            }
        }
    });
}

EXPORT void fakehd_set_motor_temperature(const char *name, double t) {
    WITH_DEV(name, for (int k = 0; k < 6; k++) d->temperature[k] = t);
}

EXPORT void fakehd_set_workspace(const char *name, const double ws_mm[6]) {
    WITH_DEV(name, memcpy(d->workspace, ws_mm, sizeof d->workspace));
}

EXPORT void fakehd_set_limits(const char *name, double stiffness_n_per_mm, double damping_ns_per_mm, int input_dof,
                              int output_dof) {
    WITH_DEV(name, {
        d->max_stiffness = stiffness_n_per_mm;
        d->max_damping = damping_ns_per_mm;
        d->input_dof = input_dof;
        d->output_dof = output_dof;
    });
}

EXPORT void fakehd_inject_error(unsigned code) { __atomic_store_n(&pending_error, code, __ATOMIC_RELEASE); }

EXPORT void fakehd_fail_next_init(unsigned code) { __atomic_store_n(&pending_init_error, code, __ATOMIC_RELEASE); }

EXPORT void fakehd_stall_callback(int ms) { __atomic_store_n(&stall_ms, ms, __ATOMIC_RELEASE); }

EXPORT int fakehd_scheduler_running(void) { return __atomic_load_n(&running, __ATOMIC_ACQUIRE); }

EXPORT int fakehd_callback_count(void) {
    int n = 0;
    pthread_mutex_lock(&sched_mu);
    for (int i = 0; i < MAX_CB; i++) n += cbs[i].active;
    pthread_mutex_unlock(&sched_mu);
    return n;
}

EXPORT long fakehd_ticks(void) { return __atomic_load_n(&ticks, __ATOMIC_ACQUIRE); }
