//! A SIGTERM is never lost: iceoryx2 reports a termination request to the first check that
//! looks (its signal handler's last signal is swapped out), so a loop that ignores one `sleep`
//! result used to miss it and run on forever. `Ipc` latches it for the whole process.
//!
//! Its own test binary (one test): the signal goes to this whole process.

use std::time::Duration;

use sono_ipc::types::Namespace;
use sono_ipc::{Ipc, IpcSettings};

#[test]
fn a_termination_request_seen_by_an_ignored_sleep_is_still_seen_afterwards() {
    let ns = format!("t{}-latch", std::process::id());
    let dir = std::env::temp_dir().join(format!("sono-ipc-test-{ns}"));
    std::fs::create_dir_all(&dir).unwrap();
    let settings = IpcSettings {
        namespace: Namespace::new(&ns).unwrap(),
        root_dir: Some(dir.display().to_string()),
    };
    let ipc = Ipc::open(&settings, "latch").unwrap();
    let other = Ipc::open(&settings, "latch-other").unwrap();
    // The first check installs iceoryx2's handlers (else SIGTERM would kill the test).
    assert!(!ipc.shutdown_requested());
    assert!(ipc.sleep(Duration::from_millis(1)));

    // SAFETY: raise(3) with a signal whose handler iceoryx2 installed.
    assert_eq!(unsafe { libc::raise(libc::SIGTERM) }, 0);
    let _ignored = ipc.sleep(Duration::from_millis(5));

    assert!(ipc.shutdown_requested(), "the request was lost");
    assert!(ipc.shutdown_requested(), "and stays seen");
    assert!(!ipc.sleep(Duration::from_millis(5)));
    assert!(
        other.shutdown_requested(),
        "every node of the process sees it"
    );
    drop((ipc, other));
    let _ = Ipc::remove_namespace_files(&settings);
    let _ = std::fs::remove_dir_all(&dir);
}
