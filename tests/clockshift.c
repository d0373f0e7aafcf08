/* Shifts CLOCK_REALTIME by the int64 ns in the file $CLOCKSHIFT_FILE (read live, mmapped),
   and takes the shift back out of absolute realtime deadlines, so a process under
   LD_PRELOAD sees its system clock stepped as NTP steps it, while its timed waits keep
   their real length. Test plumbing for tests/test_timers.py (written by a review,
   2026-12-17); not part of the product. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <time.h>
#include <stdint.h>
#include <sys/mman.h>
#include <fcntl.h>
#include <unistd.h>
#include <pthread.h>
#include <semaphore.h>
#include <sys/time.h>
#include <stdlib.h>
static volatile int64_t *off = 0;
static int (*real_cg)(clockid_t, struct timespec *) = 0;
static void init(void) {
  if (!real_cg) real_cg = dlsym(RTLD_NEXT, "clock_gettime");
  if (!off) {
    int fd = open(getenv("CLOCKSHIFT_FILE") ? getenv("CLOCKSHIFT_FILE") : "/nonexistent", O_RDONLY);
    if (fd >= 0) { void *p = mmap(0, 8, PROT_READ, MAP_SHARED, fd, 0); if (p != MAP_FAILED) off = p; close(fd); }
  }
}
static int64_t cur(void) { init(); return off ? *off : 0; }
static struct timespec unshift(const struct timespec *a) {
  int64_t ns = (int64_t)a->tv_sec * 1000000000LL + a->tv_nsec - cur();
  struct timespec r = { ns / 1000000000LL, ns % 1000000000LL }; return r;
}
int clock_gettime(clockid_t c, struct timespec *ts) {
  init();
  int r = real_cg(c, ts);
  if (r == 0 && off && (c == CLOCK_REALTIME || c == CLOCK_REALTIME_COARSE)) {
    int64_t ns = (int64_t)ts->tv_sec * 1000000000LL + ts->tv_nsec + *off;
    ts->tv_sec = ns / 1000000000LL; ts->tv_nsec = ns % 1000000000LL;
  }
  return r;
}
int gettimeofday(struct timeval *tv, void *tz) {
  struct timespec ts; clock_gettime(CLOCK_REALTIME, &ts);
  tv->tv_sec = ts.tv_sec; tv->tv_usec = ts.tv_nsec / 1000; return 0;
}
int pthread_cond_timedwait(pthread_cond_t *c, pthread_mutex_t *m, const struct timespec *a) {
  static int (*real)(pthread_cond_t *, pthread_mutex_t *, const struct timespec *) = 0;
  if (!real) real = dlvsym(RTLD_NEXT, "pthread_cond_timedwait", "GLIBC_2.3.2");
  struct timespec u = unshift(a); return real(c, m, &u);
}
int pthread_cond_clockwait(pthread_cond_t *c, pthread_mutex_t *m, clockid_t k, const struct timespec *a) {
  static int (*real)(pthread_cond_t *, pthread_mutex_t *, clockid_t, const struct timespec *) = 0;
  if (!real) real = dlsym(RTLD_NEXT, "pthread_cond_clockwait");
  if (k == CLOCK_REALTIME) { struct timespec u = unshift(a); return real(c, m, k, &u); }
  return real(c, m, k, a);
}
int sem_timedwait(sem_t *s, const struct timespec *a) {
  static int (*real)(sem_t *, const struct timespec *) = 0;
  if (!real) real = dlsym(RTLD_NEXT, "sem_timedwait");
  struct timespec u = unshift(a); return real(s, &u);
}
int clock_nanosleep(clockid_t k, int f, const struct timespec *a, struct timespec *rem) {
  static int (*real)(clockid_t, int, const struct timespec *, struct timespec *) = 0;
  if (!real) real = dlsym(RTLD_NEXT, "clock_nanosleep");
  if (k == CLOCK_REALTIME && (f & TIMER_ABSTIME)) { struct timespec u = unshift(a); return real(k, f, &u, rem); }
  return real(k, f, a, rem);
}
