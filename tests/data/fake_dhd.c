/* A fake Force Dimension DHD library for rheotouch's tests: the entry points rheotouch
 * uses, a stylus moving along +x at 20 mm/s from the origin (metres, as the SDK gives
 * them) and turning about z at 0.5 rad/s (dhdGetOrientationFrame, rows), and a log of
 * every call that matters (FAKE_DHD_LOG, one line each: open, enable, force fx fy fz,
 * wrench fx fy fz tx ty tz, close). FAKE_DHD_TYPE sets the system type (default 33,
 * omega.3: no wrist); 104 (sigma.7) has an actuated wrist. FAKE_DHD_LIMIT sets what
 * dhdGetMaxForce returns (default -1: no limit). FAKE_DHD_FAIL=open makes dhdOpen fail
 * ("no device found"); FAKE_DHD_FAIL=lost makes every position read from the 300th on
 * fail ("communication error: device lost") while forces still go through. */
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static FILE *logf_;
static const char *err_ = "no error";
static struct timespec t0_;
static long reads_;

static void logline(const char *text) {
    if (!logf_) {
        const char *p = getenv("FAKE_DHD_LOG");
        if (p) logf_ = fopen(p, "w");
    }
    if (logf_) { fputs(text, logf_); fputc('\n', logf_); fflush(logf_); }
}

static int failing(const char *what) {
    const char *f = getenv("FAKE_DHD_FAIL");
    return f && strcmp(f, what) == 0;
}

static int system_type(void) {
    const char *t = getenv("FAKE_DHD_TYPE");
    return t ? atoi(t) : 33;
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (t.tv_sec - t0_.tv_sec) + 1e-9 * (t.tv_nsec - t0_.tv_nsec);
}

const char *dhdErrorGetLastStr(void) { return err_; }

int dhdOpen(void) {
    clock_gettime(CLOCK_MONOTONIC, &t0_);
    reads_ = 0;
    if (failing("open")) { err_ = "no device found"; logline("open failed"); return -1; }
    logline("open");
    return 0;
}

int dhdOpenID(char id) {
    if (id != 0) { err_ = "no such device"; return -1; }
    return dhdOpen();
}

int dhdClose(char id) { (void)id; logline("close"); if (logf_) { fclose(logf_); logf_ = NULL; } return 0; }

int dhdEnableForce(bool on, char id) { (void)id; logline(on ? "enable 1" : "enable 0"); return 0; }

int dhdGetSystemType(char id) { (void)id; return system_type(); }

const char *dhdGetSystemName(char id) {
    (void)id;
    return system_type() == 104 ? "sigma.7" : "omega.3";
}

bool dhdHasWrist(char id) { (void)id; return system_type() == 104; }
bool dhdHasActiveWrist(char id) { (void)id; return system_type() == 104; }

double dhdGetMaxForce(char id) {
    (void)id;
    const char *l = getenv("FAKE_DHD_LIMIT");
    return l ? atof(l) : -1.0;
}

int dhdGetPosition(double *x, double *y, double *z, char id) {
    (void)id;
    if (failing("lost") && ++reads_ >= 300) { err_ = "communication error: device lost"; return -1; }
    *x = 0.02 * now_s();
    *y = 0.0;
    *z = 0.0;
    return 0;
}

int dhdGetLinearVelocity(double *x, double *y, double *z, char id) {
    (void)id;
    *x = 0.02;
    *y = 0.0;
    *z = 0.0;
    return 0;
}

int dhdGetOrientationFrame(double m[3][3], char id) {
    (void)id;
    double a = 0.5 * now_s(), c = cos(a), s = sin(a);
    double r[3][3] = {{c, -s, 0.0}, {s, c, 0.0}, {0.0, 0.0, 1.0}};
    memcpy(m, r, sizeof r);
    return 0;
}

unsigned int dhdGetButtonMask(char id) { (void)id; return 0; }

int dhdSetForce(double fx, double fy, double fz, char id) {
    (void)id;
    char line[160];
    snprintf(line, sizeof line, "force %.17g %.17g %.17g", fx, fy, fz);
    logline(line);
    return 0;
}

int dhdSetForceAndTorque(double fx, double fy, double fz, double tx, double ty, double tz, char id) {
    (void)id;
    char line[320];
    snprintf(line, sizeof line, "wrench %.17g %.17g %.17g %.17g %.17g %.17g", fx, fy, fz, tx, ty, tz);
    logline(line);
    return 0;
}
