/*
 * probe.c: asking a candidate interpreter about itself, in a child process of its own process group
 * (probe.h): its version, its shared libpython, whether numpy imports, whether it is externally
 * managed (PEP 668). The answer may take ABS_COSIM_PROBE_TIMEOUT seconds (default 60); then the whole
 * group is killed, so a wrapper script that does not exec leaves nothing behind.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "probe.h"

#define PROBE_SECONDS 60.0 /* default of ABS_COSIM_PROBE_TIMEOUT */

static const char QUERY[] =
    "import os, sys, sysconfig\n"
    "def lib():\n"
    "    d = sysconfig.get_config_var('LIBDIR') or ''\n"
    "    m = sysconfig.get_config_var('MULTIARCH') or ''\n"
    "    for n in (sysconfig.get_config_var('INSTSONAME'), sysconfig.get_config_var('LDLIBRARY')):\n"
    "        if n and '.so' in n:\n"
    "            for f in (d, os.path.join(d, m)):\n"
    "                if os.path.isfile(os.path.join(f, n)):\n"
    "                    return os.path.join(f, n)\n"
    "    return ''\n"
    "print('executable=' + sys.executable)\n"
    "print('version=%d.%d' % sys.version_info[:2])\n"
    "print('libpython=' + lib())\n"
    "print('managed=%d' % os.path.isfile(os.path.join(sysconfig.get_path('stdlib'), 'EXTERNALLY-MANAGED')))\n"
    "try:\n"
    "    import numpy\n"
    "    print('numpy=' + numpy.__version__)\n"
    "except BaseException as e:\n"
    "    print('numpy_error=' + (type(e).__name__ + ': ' + str(e)).replace(chr(10), ' '))\n";


void answer_value(const char *out, const char *key, char *dst, size_t size) {
    size_t k = strlen(key);
    for (const char *line = out; line && *line; line = strchr(line, '\n') ? strchr(line, '\n') + 1 : NULL) {
        if (strncmp(line, key, k) == 0 && line[k] == '=') {
            const char *v = line + k + 1, *e = strchr(v, '\n');
            size_t n = e ? (size_t)(e - v) : strlen(v);
            if (n >= size) n = size - 1;
            memcpy(dst, v, n);
            dst[n] = '\0';
            return;
        }
    }
    dst[0] = '\0';
}

/* How long a candidate may take to answer: ABS_COSIM_PROBE_TIMEOUT [s] if it is a number > 0. */
static double probe_seconds(void) {
    const char *text = getenv("ABS_COSIM_PROBE_TIMEOUT");
    char *end = NULL;
    double s = text ? strtod(text, &end) : 0.0;
    return text && end != text && *end == '\0' && s > 0.0 && s < 1e6 ? s : PROBE_SECONDS;
}

/* The child of ask(): a process group of its own (the timeout kills all of it), stdin and stderr
 * /dev/null, stdout the pipe, cwd /, then exe -c QUERY. */
static void run_query(const char *exe, int fd[2]) {
    setpgid(0, 0);
    int null = open("/dev/null", O_RDWR);
    if (null >= 0) {
        dup2(null, 0);
        dup2(null, 2);
    }
    dup2(fd[1], 1);
    close(fd[0]);
    if (chdir("/") != 0) _exit(126);
    char *const argv[] = {(char *)exe, "-c", (char *)QUERY, NULL};
    execv(exe, argv);
    _exit(127);
}

/* Read the child's answer into out (at most size - 1 bytes) for at most `limit` s; 0 on timeout. */
static int read_answer(int fd, char *out, size_t size, double limit) {
    size_t n = 0;
    int answered = 1;
    struct timespec start, now;
    clock_gettime(CLOCK_MONOTONIC, &start);
    for (;;) {
        struct pollfd p = {fd, POLLIN, 0};
        int r = poll(&p, 1, 100);
        clock_gettime(CLOCK_MONOTONIC, &now);
        if ((double)(now.tv_sec - start.tv_sec) + 1e-9 * (double)(now.tv_nsec - start.tv_nsec) > limit) {
            answered = 0;
            break;
        }
        if (r <= 0) continue;
        ssize_t k = read(fd, out + n, size - 1 - n);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) break;
        n += (size_t)k;
        if (n == size - 1) break;
    }
    out[n] = '\0';
    return answered;
}

/* Run `exe -c QUERY` and parse its answer into it. 1 when it answered as a Python. */
int ask(const char *exe, Interpreter *it, Text *why) {
    int fd[2] = {-1, -1}, status = 0, ok = 0;
    char out[8192];
    pid_t pid = -1;
    if (pipe(fd) != 0) {
        text_add(why, "cannot start it (pipe: %s)", strerror(errno));
        goto cleanup;
    }
    pid = fork();
    if (pid < 0) {
        text_add(why, "cannot start it (%s)", strerror(errno));
        goto cleanup;
    }
    if (pid == 0) run_query(exe, fd);
    setpgid(pid, pid); /* also here: whichever runs first, the group exists before a kill */
    close(fd[1]);
    fd[1] = -1;
    double limit = probe_seconds();
    if (!read_answer(fd[0], out, sizeof out, limit)) {
        kill(-pid, SIGKILL); /* the group: a wrapper that did not exec leaves its children in it */
        kill(pid, SIGKILL);
        text_add(why, "no answer within %g s (ABS_COSIM_PROBE_TIMEOUT; the candidate and everything it started "
                      "were stopped)", limit);
    }
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
    answer_value(out, "executable", it->executable, sizeof it->executable);
    answer_value(out, "version", it->version, sizeof it->version);
    answer_value(out, "libpython", it->libpython, sizeof it->libpython);
    answer_value(out, "numpy", it->numpy, sizeof it->numpy);
    answer_value(out, "numpy_error", it->numpy_error, sizeof it->numpy_error);
    answer_value(out, "managed", it->managed, sizeof it->managed);
    ok = it->version[0] != '\0';
    if (!ok && !why->n)
        text_add(why, "did not run as Python (exit status %d)", WIFEXITED(status) ? WEXITSTATUS(status) : -1);
cleanup:
    if (fd[0] >= 0) close(fd[0]);
    if (fd[1] >= 0) close(fd[1]);
    return ok;
}
