//! SIGUSR1 as a request to checkpoint and stop: Slurm sends it ahead of a job's time limit
//! (`--signal=B:USR1@120`). The handler only sets a flag (the one thing a signal handler may
//! safely do); the step loop reads it and writes its checkpoint at the next step.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_usr1(_: libc::c_int) {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the SIGUSR1 handler (`dembal sim`, `run` and `run-one` do; a library user
/// chooses). Without it SIGUSR1 ends the process, as by default.
pub fn install_checkpoint_signal() {
    let handler: extern "C" fn(libc::c_int) = on_usr1;
    // SAFETY: the handler only stores into an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGUSR1, handler as libc::sighandler_t);
    }
}

/// Whether SIGUSR1 arrived since the handler was installed.
pub fn checkpoint_requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}
