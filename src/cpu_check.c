/*
 * The CPU check of a kinevo whose code may use extensions beyond baseline x86-64 (x86-64-v3 by
 * .cargo/config.toml; docs/physics.md, "Built for x86-64-v3"). The compiler may put an AVX
 * instruction anywhere in kinevo's Rust code, even in main's first lines, so on an older CPU the
 * process would die of SIGILL without a word. This file is compiled for baseline x86-64
 * (build.rs) and runs as a constructor, before main: it names the extensions the build uses
 * (KINEVO_NEED_<name>) that this CPU lacks, and how to build for it, in one line, and exits 1.
 */
#if defined(__AVX__) || defined(__AVX2__) || defined(__FMA__) || defined(__BMI__) || \
    defined(__BMI2__) || defined(__SSE3__)
#error "cpu_check.c must be compiled for baseline x86-64: it runs on the CPUs it refuses"
#endif

#include <stdio.h>
#include <unistd.h>

/* Tests `gcc_name` (as __builtin_cpu_supports names it) and keeps `name` (rustc's) if missing. */
#define CHECK(name, gcc_name)                                                                   \
    if (!__builtin_cpu_supports(gcc_name)) missing[n++] = name;

__attribute__((constructor)) static void kinevo_require_cpu(void) {
    /* Needed before __builtin_cpu_supports in a constructor (GCC's manual). The AVX checks
     * include the operating system's support for the AVX registers (XGETBV). */
    __builtin_cpu_init();
    const char *missing[32];
    int n = 0;
#ifdef KINEVO_NEED_sse3
    CHECK("sse3", "sse3")
#endif
#ifdef KINEVO_NEED_ssse3
    CHECK("ssse3", "ssse3")
#endif
#ifdef KINEVO_NEED_sse4_1
    CHECK("sse4.1", "sse4.1")
#endif
#ifdef KINEVO_NEED_sse4_2
    CHECK("sse4.2", "sse4.2")
#endif
#ifdef KINEVO_NEED_popcnt
    CHECK("popcnt", "popcnt")
#endif
#ifdef KINEVO_NEED_avx
    CHECK("avx", "avx")
#endif
#ifdef KINEVO_NEED_avx2
    CHECK("avx2", "avx2")
#endif
#ifdef KINEVO_NEED_fma
    CHECK("fma", "fma")
#endif
#ifdef KINEVO_NEED_bmi1
    CHECK("bmi1", "bmi")
#endif
#ifdef KINEVO_NEED_bmi2
    CHECK("bmi2", "bmi2")
#endif
#ifdef KINEVO_NEED_f16c
    CHECK("f16c", "f16c")
#endif
#ifdef KINEVO_NEED_lzcnt
    CHECK("lzcnt", "lzcnt")
#endif
#ifdef KINEVO_NEED_movbe
    CHECK("movbe", "movbe")
#endif
#ifdef KINEVO_NEED_avx512f
    CHECK("avx512f", "avx512f")
#endif
#ifdef KINEVO_NEED_avx512bw
    CHECK("avx512bw", "avx512bw")
#endif
#ifdef KINEVO_NEED_avx512cd
    CHECK("avx512cd", "avx512cd")
#endif
#ifdef KINEVO_NEED_avx512dq
    CHECK("avx512dq", "avx512dq")
#endif
#ifdef KINEVO_NEED_avx512vl
    CHECK("avx512vl", "avx512vl")
#endif
    if (n == 0) return;
    fputs("error: this kinevo was built for " KINEVO_BUILT_FOR " and this CPU lacks ", stderr);
    for (int i = 0; i < n; i++) {
        fputs(missing[i], stderr);
        fputs(i + 1 < n ? ", " : "", stderr);
    }
    fputs("; build it for this CPU with RUSTFLAGS=\"-C target-cpu=native\" cargo build --release\n",
          stderr);
    /* _exit: no destructor of a program that never started (stderr is unbuffered). */
    _exit(1);
}
