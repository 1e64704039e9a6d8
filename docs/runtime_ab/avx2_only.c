/* An AVX2-only CPU, emulated on an AVX-512 one, for issue 20's "p50 on an AVX2 machine".
 *
 * Every library of the runtime picks its kernels from the CPUID instruction when it loads:
 * numpy's dispatch, OpenBLAS, OpenCV, ONNX Runtime's MLAS, OpenVINO and oneDNN. None of them
 * has a switch for all of it (ONNX Runtime has none at all), so this shared object, preloaded
 * (LD_PRELOAD), makes the process's CPUID instructions trap and answers them with the AVX-512
 * family (and AVX-VNNI, AVX512_BF16, AMX, GFNI) cleared: the libraries then take the code
 * paths of an AVX2-only CPU of the same cores, caches and clock. It is a measurement tool, not
 * an AVX2 machine: a real one (the AVX2-only EPYC seen before) has other cores.
 *
 * How: Linux's CPUID faulting (arch_prctl ARCH_SET_CPUID, /proc/cpuinfo flag `cpuid_fault`)
 * turns CPUID into a SIGSEGV. The handler re-enables CPUID for itself, runs it, clears the
 * bits, writes the registers back and steps over the 2-byte instruction. The setting is kept
 * by threads and forks and reset by exec, where the preload runs again. Other SIGSEGVs go to
 * whatever handler the program installs: sigaction and signal are wrapped for SIGSEGV so that
 * e.g. Python's faulthandler is chained behind this one instead of replacing it.
 *
 *   cc -O2 -shared -fPIC -o avx2_only.so avx2_only.c -ldl
 *   LD_PRELOAD=$PWD/avx2_only.so python -c "import numpy"   (docs/runtime_ab/avx2_ab.sh)
 *
 * It exits with status 3 and a message where the kernel or CPU cannot fault CPUID.
 *
 * Limits: a trapped CPUID needs SIGSEGV deliverable, so the wrappers below keep SIGSEGV out of
 * every signal mask the program sets (a program cannot block SIGSEGV under it). Statically
 * linked programs and code run before the preload (glibc's own start-up: avx2_ab.sh passes
 * GLIBC_TUNABLES) are not masked. The program's handler is read without a lock, so
 * installing one while another thread faults is a race, as it would be with one handler.
 */
#define _GNU_SOURCE
#include <asm/prctl.h>
#include <cpuid.h>
#include <dlfcn.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <ucontext.h>
#include <unistd.h>

#ifndef ARCH_SET_CPUID
#define ARCH_SET_CPUID 0x1012
#endif

#define BIT(n) (1u << (n))

typedef int (*sigaction_fn)(int, const struct sigaction *, struct sigaction *);
typedef int (*sigmask_fn)(int, const sigset_t *, sigset_t *);
typedef sighandler_t (*signal_fn)(int, sighandler_t);

/* The handler the program asked for, chained behind ours. */
static struct sigaction program_segv;

static sigaction_fn real_sigaction(void) {
    static sigaction_fn real;
    if (!real) real = (sigaction_fn)dlsym(RTLD_NEXT, "sigaction");
    return real;
}

/* Clear what an AVX2-only x86-64 (Zen 2/3, Haswell..Comet Lake) lacks. Leaf and bit numbers:
 * Intel SDM vol. 2A, CPUID; AMD APM vol. 3, appendix E. */
static void clear_avx512(unsigned leaf, unsigned sub, unsigned *a, unsigned *b, unsigned *c,
                         unsigned *d) {
    if (leaf == 7 && sub == 0) {
        /* AVX512 F, DQ, IFMA, PF, ER, CD, BW, VL */
        *b &= ~(BIT(16) | BIT(17) | BIT(21) | BIT(26) | BIT(27) | BIT(28) | BIT(30) | BIT(31));
        /* AVX512 VBMI, VBMI2, GFNI, AVX512 VNNI, BITALG, VPOPCNTDQ */
        *c &= ~(BIT(1) | BIT(6) | BIT(8) | BIT(11) | BIT(12) | BIT(14));
        /* AVX512 4VNNIW, 4FMAPS, VP2INTERSECT, AMX-BF16, AVX512 FP16, AMX-TILE, AMX-INT8 */
        *d &= ~(BIT(2) | BIT(3) | BIT(8) | BIT(22) | BIT(23) | BIT(24) | BIT(25));
    } else if (leaf == 7 && sub == 1) {
        /* AVX-VNNI, AVX512_BF16, AMX-FP16, AVX-IFMA */
        *a &= ~(BIT(4) | BIT(5) | BIT(21) | BIT(23));
        /* AVX-VNNI-INT8, AVX-NE-CONVERT, AMX-COMPLEX, AVX10 */
        *d &= ~(BIT(4) | BIT(5) | BIT(8) | BIT(19));
    } else if (leaf == 0xD && sub == 0) {
        /* the XSAVE state components of AVX-512 (opmask, ZMM_Hi256, Hi16_ZMM) and AMX (tiles) */
        *a &= ~(BIT(5) | BIT(6) | BIT(7) | BIT(17) | BIT(18));
    } else if (leaf == 0x24) { /* AVX10's own leaf */
        *a = *b = *c = *d = 0;
    }
}

static void default_action(void) {
    struct sigaction dfl;
    memset(&dfl, 0, sizeof dfl);
    dfl.sa_handler = SIG_DFL;
    real_sigaction()(SIGSEGV, &dfl, NULL);
}

static void on_segv(int sig, siginfo_t *info, void *context) {
    ucontext_t *uc = context;
    greg_t *regs = uc->uc_mcontext.gregs;
    /* A faulting CPUID is a #GP (SI_KERNEL) at a mapped instruction; anything else (a bad
     * address, a kill()) must not be read as one. */
    const unsigned char *ip = (const unsigned char *)regs[REG_RIP];
    if (info->si_code == SI_KERNEL && ip[0] == 0x0F && ip[1] == 0xA2) {
        unsigned leaf = (unsigned)regs[REG_RAX], sub = (unsigned)regs[REG_RCX];
        unsigned a, b, c, d;
        syscall(SYS_arch_prctl, ARCH_SET_CPUID, 1);
        __cpuid_count(leaf, sub, a, b, c, d);
        syscall(SYS_arch_prctl, ARCH_SET_CPUID, 0);
        clear_avx512(leaf, sub, &a, &b, &c, &d);
        regs[REG_RAX] = a;
        regs[REG_RBX] = b;
        regs[REG_RCX] = c;
        regs[REG_RDX] = d;
        regs[REG_RIP] += 2;
        return;
    }
    struct sigaction program = program_segv;
    int has_handler = (program.sa_flags & SA_SIGINFO) ? program.sa_sigaction != NULL
                      : (program.sa_handler != SIG_DFL && program.sa_handler != SIG_IGN);
    if (has_handler) {
        /* As the kernel would have run it: its mask (restored when we return; SIGSEGV stays
         * deliverable, see the limits above) and its reset. */
        pthread_sigmask(SIG_BLOCK, &program.sa_mask, NULL);
        if (program.sa_flags & SA_RESETHAND) {
            memset(&program_segv, 0, sizeof program_segv);
            program_segv.sa_handler = SIG_DFL;
        }
        if (program.sa_flags & SA_SIGINFO)
            program.sa_sigaction(sig, info, context);
        else
            program.sa_handler(sig);
        return;
    }
    /* No handler: the default action. A fault of the instruction repeats on return, so that
     * the core dump shows the faulting instruction; a sent signal is sent again. */
    default_action();
    if (info->si_code <= 0) raise(SIGSEGV);
}

/* SIGSEGV out of a signal set, so that a trapped CPUID is always deliverable. */
static const sigset_t *without_segv(const sigset_t *set, sigset_t *copy) {
    if (!set || !sigismember(set, SIGSEGV)) return set;
    *copy = *set;
    sigdelset(copy, SIGSEGV);
    return copy;
}

int sigaction(int sig, const struct sigaction *act, struct sigaction *old) {
    if (sig != SIGSEGV) {
        if (!act) return real_sigaction()(sig, act, old);
        struct sigaction mine = *act;
        sigdelset(&mine.sa_mask, SIGSEGV);
        return real_sigaction()(sig, &mine, old);
    }
    struct sigaction before = program_segv;
    if (act) program_segv = *act;
    if (old) *old = before;
    return 0;
}

sighandler_t signal(int sig, sighandler_t handler) {
    if (sig != SIGSEGV) {
        static signal_fn real;
        if (!real) real = (signal_fn)dlsym(RTLD_NEXT, "signal");
        return real(sig, handler);
    }
    struct sigaction act, old;
    memset(&act, 0, sizeof act);
    act.sa_handler = handler;
    act.sa_flags = SA_RESTART;
    sigaction(sig, &act, &old);
    return old.sa_handler;
}

int pthread_sigmask(int how, const sigset_t *set, sigset_t *old) {
    static sigmask_fn real;
    if (!real) real = (sigmask_fn)dlsym(RTLD_NEXT, "pthread_sigmask");
    sigset_t copy;
    return real(how, how == SIG_UNBLOCK ? set : without_segv(set, &copy), old);
}

int sigprocmask(int how, const sigset_t *set, sigset_t *old) {
    static sigmask_fn real;
    if (!real) real = (sigmask_fn)dlsym(RTLD_NEXT, "sigprocmask");
    sigset_t copy;
    return real(how, how == SIG_UNBLOCK ? set : without_segv(set, &copy), old);
}

__attribute__((constructor)) static void start(void) {
    struct sigaction act;
    memset(&act, 0, sizeof act);
    act.sa_sigaction = on_segv;
    /* SA_ONSTACK: a program's handler that needs its alternate stack (a stack overflow, e.g.
     * Python's faulthandler) gets it. */
    act.sa_flags = SA_SIGINFO | SA_NODEFER | SA_ONSTACK;
    sigemptyset(&act.sa_mask);
    real_sigaction()(SIGSEGV, &act, &program_segv); /* one set before the preload is chained */
    if (syscall(SYS_arch_prctl, ARCH_SET_CPUID, 0) != 0) {
        fprintf(stderr, "avx2_only: this kernel or CPU cannot fault CPUID (no cpuid_fault in "
                        "/proc/cpuinfo), so AVX-512 cannot be hidden from the libraries\n");
        exit(3);
    }
}
