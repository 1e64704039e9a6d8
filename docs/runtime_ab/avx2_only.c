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
 */
#define _GNU_SOURCE
#include <asm/prctl.h>
#include <cpuid.h>
#include <dlfcn.h>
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
        /* AVX-VNNI, AVX512_BF16, AVX-IFMA; AVX-VNNI-INT8, AVX-NE-CONVERT */
        *a &= ~(BIT(4) | BIT(5) | BIT(23));
        *d &= ~(BIT(4) | BIT(5));
    } else if (leaf == 0xD && sub == 0) {
        /* the XSAVE state components of AVX-512 (opmask, ZMM_Hi256, Hi16_ZMM) */
        *a &= ~(BIT(5) | BIT(6) | BIT(7));
    }
}

static void on_segv(int sig, siginfo_t *info, void *context) {
    ucontext_t *uc = context;
    greg_t *regs = uc->uc_mcontext.gregs;
    const unsigned char *ip = (const unsigned char *)regs[REG_RIP];
    if (ip[0] == 0x0F && ip[1] == 0xA2) { /* CPUID */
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
    if (program_segv.sa_flags & SA_SIGINFO) {
        if (program_segv.sa_sigaction) {
            program_segv.sa_sigaction(sig, info, context);
            return;
        }
    } else if (program_segv.sa_handler != SIG_DFL && program_segv.sa_handler != SIG_IGN) {
        program_segv.sa_handler(sig);
        return;
    }
    struct sigaction dfl;
    memset(&dfl, 0, sizeof dfl);
    dfl.sa_handler = SIG_DFL;
    real_sigaction()(SIGSEGV, &dfl, NULL);
    raise(SIGSEGV); /* a real fault: the default action, with its core dump */
}

int sigaction(int sig, const struct sigaction *act, struct sigaction *old) {
    if (sig != SIGSEGV) return real_sigaction()(sig, act, old);
    if (old) *old = program_segv;
    if (act) program_segv = *act;
    return 0;
}

sighandler_t signal(int sig, sighandler_t handler) {
    struct sigaction act, old;
    memset(&act, 0, sizeof act);
    act.sa_handler = handler;
    act.sa_flags = SA_RESTART;
    if (sigaction(sig, &act, &old) != 0) return SIG_ERR;
    return old.sa_handler;
}

__attribute__((constructor)) static void start(void) {
    struct sigaction act;
    memset(&act, 0, sizeof act);
    act.sa_sigaction = on_segv;
    act.sa_flags = SA_SIGINFO | SA_NODEFER;
    sigemptyset(&act.sa_mask);
    real_sigaction()(SIGSEGV, &act, NULL);
    if (syscall(SYS_arch_prctl, ARCH_SET_CPUID, 0) != 0) {
        fprintf(stderr, "avx2_only: this kernel or CPU cannot fault CPUID (no cpuid_fault in "
                        "/proc/cpuinfo), so AVX-512 cannot be hidden from the libraries\n");
        exit(3);
    }
}
