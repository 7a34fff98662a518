/* A fake OpenHaptics HD library for rheotouch's tests: the entry points rheotouch uses,
 * a 1 kHz scheduler thread, a stylus moving along +x at 20 mm/s from the origin and
 * turning about z at 0.5 rad/s (HD_CURRENT_TRANSFORM), and a log of every call that
 * matters (FAKE_HD_LOG, one line each). FAKE_HD_DOF=6 makes it a 6-DoF output device
 * (HD_OUTPUT_DOF 6, 0.5 N*m = 500 N*mm peak torque, HD_CURRENT_TORQUE accepted and logged);
 * otherwise it has 3 and refuses a torque. FAKE_HD_CLUTCH="t0,t1" holds button 1 from t0 to
 * t1 seconds after init. FAKE_HD_FAIL=init makes hdInitDevice fail;
 * FAKE_HD_FAIL=frame makes hdEndFrame fail from the 200th frame. */
#include <math.h>
#define _GNU_SOURCE
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef unsigned int HHD;
typedef unsigned int HDCallbackCode;
typedef unsigned long HDSchedulerHandle;
typedef HDCallbackCode (*HDSchedulerCallback)(void *);
typedef struct { unsigned int errorCode; int internalErrorCode; HHD hHD; } HDErrorInfo;

static FILE *logf_;
static HDErrorInfo err_;
static HDSchedulerCallback cb_;
static void *cb_data_;
static pthread_t thread_;
static volatile int running_;
static long frames_;
static struct timespec t0_;

static void logline(const char *fmt, double a, double b, double c) {
    if (!logf_) {
        const char *p = getenv("FAKE_HD_LOG");
        if (p) logf_ = fopen(p, "w");
    }
    if (logf_) { fprintf(logf_, fmt, a, b, c); fputc('\n', logf_); fflush(logf_); }
}

static int six_dof(void) {
    const char *d = getenv("FAKE_HD_DOF");
    return d && strcmp(d, "6") == 0;
}

static int failing(const char *what) {
    const char *f = getenv("FAKE_HD_FAIL");
    return f && strcmp(f, what) == 0;
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (t.tv_sec - t0_.tv_sec) + 1e-9 * (t.tv_nsec - t0_.tv_nsec);
}

HHD hdInitDevice(const char *name) {
    (void)name;
    clock_gettime(CLOCK_MONOTONIC, &t0_);
    if (failing("init")) { err_.errorCode = 0x0201; err_.internalErrorCode = 7; logline("init failed", 0, 0, 0); return 0xFFFFFFFFu; }
    logline("init", 0, 0, 0);
    return 1;
}
void hdDisableDevice(HHD h) { (void)h; logline("disable", 0, 0, 0); }
void hdEnable(unsigned int cap) { logline("enable %g", cap, 0, 0); }
HDErrorInfo hdGetError(void) { HDErrorInfo e = err_; err_.errorCode = 0; return e; }

static void *scheduler(void *arg) {
    (void)arg;
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (running_) {
        if (cb_ && cb_(cb_data_) == 0) cb_ = NULL;
        next.tv_nsec += 1000000;
        if (next.tv_nsec >= 1000000000) { next.tv_nsec -= 1000000000; next.tv_sec++; }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
    }
    return NULL;
}

HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, unsigned short prio) {
    cb_ = cb; cb_data_ = data;
    logline("schedule %g", prio, 0, 0);
    return 42;
}
void hdUnschedule(HDSchedulerHandle h) { cb_ = NULL; logline("unschedule %g", (double)h, 0, 0); }
void hdStartScheduler(void) { running_ = 1; pthread_create(&thread_, NULL, scheduler, NULL); logline("start", 0, 0, 0); }
void hdStopScheduler(void) {
    if (running_) { running_ = 0; pthread_join(thread_, NULL); }
    logline("stop", 0, 0, 0);
}
void hdBeginFrame(HHD h) { (void)h; }
void hdEndFrame(HHD h) {
    (void)h;
    frames_++;
    if (failing("frame") && frames_ >= 200) err_.errorCode = 0x0304;
}
void hdGetDoublev(unsigned int what, double *v) {
    double t = now_s();
    switch (what) {
    case 0x2050: v[0] = 20.0 * t; v[1] = 0.0; v[2] = 0.0; break;      /* mm */
    case 0x2051: v[0] = 20.0; v[1] = 0.0; v[2] = 0.0; break;          /* mm/s */
    case 0x2602: v[0] = 1.26; break;                                   /* N/mm */
    case 0x2603: v[0] = 3.3; break;                                    /* N */
    case 0x2604: v[0] = 0.88; break;                                   /* N */
    case 0x2551: v[0] = -80; v[1] = -60; v[2] = -35; v[3] = 80; v[4] = 60; v[5] = 35; break;
    case 0x2052: {                                                     /* column-major 4x4 */
        double a = 0.5 * t, c = cos(a), s = sin(a);
        double m[16] = {c, s, 0, 0, -s, c, 0, 0, 0, 0, 1, 0, 20.0 * t, 0, 0, 1};
        memcpy(v, m, sizeof m);
        break;
    }
    case 0x2622: if (six_dof()) v[0] = 500.0; else err_.errorCode = 0x0100; break; /* N*mm */
    default: err_.errorCode = 0x0100; break;
    }
}
static int button1(void) {
    const char *c = getenv("FAKE_HD_CLUTCH");
    double a, b, t = now_s();
    return c && sscanf(c, "%lf,%lf", &a, &b) == 2 && t >= a && t < b;
}
void hdGetIntegerv(unsigned int what, int *v) {
    if (what == 0x2000) v[0] = button1() ? 1 : 0;
    else if (what == 0x2554) v[0] = six_dof() ? 6 : 3;
    else err_.errorCode = 0x0100;
}
void hdSetDoublev(unsigned int what, const double *v) {
    if (what == 0x2700) logline("force %.17g %.17g %.17g", v[0], v[1], v[2]);
    else if (what == 0x2701 && six_dof()) logline("torque %.17g %.17g %.17g", v[0], v[1], v[2]);
    else err_.errorCode = 0x0100;
}
