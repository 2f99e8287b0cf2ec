/* A full memory fence for the recording ring's counters (ring.py): on a machine whose
   stores another core may see out of order (ARM, POWER, RISC-V; not x86), a record's
   bytes must be visible before the counter that publishes them, and read before the
   counter that frees their room. GCC's and clang's builtin, in C99. */
void ilfas_fence(void) { __atomic_thread_fence(__ATOMIC_SEQ_CST); }
