/*
 * The CPU check of a kinevo built for x86-64-v3 (.cargo/config.toml; docs/physics.md, "Built for
 * x86-64-v3"). The compiler may put AVX instructions anywhere in kinevo's Rust code, even in
 * main's first lines, so on an older CPU the process would die of SIGILL without a word. This
 * file is compiled for plain x86-64 (build.rs) and runs as a constructor, before main: it names
 * the missing extensions and how to build for this CPU, in one line, and exits with status 1.
 */
#include <stdio.h>
#include <stdlib.h>

__attribute__((constructor)) static void kinevo_require_cpu(void) {
    /* Needed before __builtin_cpu_supports in a constructor (GCC's manual). The checks include
     * the operating system's support for the AVX registers (XGETBV). */
    __builtin_cpu_init();
    const char *missing[5];
    int n = 0;
    if (!__builtin_cpu_supports("avx")) missing[n++] = "avx";
    if (!__builtin_cpu_supports("avx2")) missing[n++] = "avx2";
    if (!__builtin_cpu_supports("fma")) missing[n++] = "fma";
    if (!__builtin_cpu_supports("bmi")) missing[n++] = "bmi1";
    if (!__builtin_cpu_supports("bmi2")) missing[n++] = "bmi2";
    if (n == 0) return;
    fputs("error: this kinevo was built for x86-64-v3 CPUs (.cargo/config.toml) and this CPU lacks ",
          stderr);
    for (int i = 0; i < n; i++) {
        fputs(missing[i], stderr);
        fputs(i + 1 < n ? ", " : "", stderr);
    }
    fputs("; build it for this CPU with RUSTFLAGS=\"-C target-cpu=native\" cargo build --release\n",
          stderr);
    exit(1);
}
