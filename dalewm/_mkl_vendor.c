/* MKL's CPU-vendor check, answered "yes".
 *
 * The MKL that torch's x86 wheels link statically picks its kernels by asking whether the CPU is an
 * Intel one (mkl_serv_intel_cpu_true, exported from libtorch_cpu.so); on other x86 CPUs the answer
 * sends every sgemm down a generic SSE path at a fraction of what the core's AVX2 / AVX-512 units do.
 * Loaded with RTLD_GLOBAL before torch, this definition interposes MKL's own, so MKL dispatches on
 * the CPU's feature bits alone. dalewm/numerics.py decides whether to load it (only where a probe
 * finds it faster and agreeing with the default path to float32 tolerance).
 */
int mkl_serv_intel_cpu_true(void) { return 1; }
