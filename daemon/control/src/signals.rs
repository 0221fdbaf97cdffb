//! SIGTERM and SIGINT as a flag the loop polls: a clean shutdown (retract, disable the drives)
//! instead of dying mid-contact.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the handlers for SIGTERM and SIGINT.
pub fn install() -> std::io::Result<()> {
    for signal in [libc::SIGTERM, libc::SIGINT] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        let previous =
            unsafe { libc::signal(signal, on_signal as *const () as libc::sighandler_t) };
        if previous == libc::SIG_ERR {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Asks for the same clean shutdown as a signal (the supervisor does, when the client bridge
/// is gone: no EStop could reach the loop any more).
pub fn request_shutdown() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// True once SIGTERM or SIGINT arrived, or [`request_shutdown`] was called. RT-safe.
pub fn shutdown_requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}
