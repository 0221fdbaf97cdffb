//! The namespace's shared-memory files: no other local user may write them (iceoryx2 creates
//! its node-management segment writable by all; 16 bytes of 0xff in it locked every client out,
//! the estop included), and a file planted writable for all by another user is refused.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;

use sono_ipc::types::Namespace;
use sono_ipc::{Ipc, IpcSettings, SHM_DIR};

/// The unprivileged user the checks run as (`nobody` on Debian).
const NOBODY: u32 = 65534;

fn settings(name: &str) -> (IpcSettings, PathBuf) {
    let ns = format!("tacc{}-{name}", std::process::id());
    let root = std::env::temp_dir().join(format!("sono-{ns}"));
    std::fs::create_dir_all(&root).unwrap();
    let settings = IpcSettings {
        namespace: Namespace::new(&ns).unwrap(),
        root_dir: Some(format!("{}/", root.display())),
    };
    (settings, root)
}

fn namespace_files(settings: &IpcSettings) -> Vec<PathBuf> {
    let prefix = settings.namespace.file_prefix();
    std::fs::read_dir(SHM_DIR)
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| n.starts_with(&prefix))
        })
        .map(|e| e.path())
        .collect()
}

fn mgmt_file(settings: &IpcSettings) -> PathBuf {
    namespace_files(settings)
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with("global_mgmt"))
        .expect("iceoryx2's node-management segment")
}

#[test]
fn no_other_user_can_write_a_namespace_file_and_a_planted_one_is_refused() {
    let (settings, root) = settings("perm");
    let ipc = Ipc::open(&settings, "perm-test").unwrap();
    let _publisher = ipc.publisher(sono_ipc::types::topics::STATE).unwrap();
    let files = namespace_files(&settings);
    assert!(!files.is_empty());
    for f in &files {
        let mode = std::fs::metadata(f).unwrap().mode() & 0o777;
        assert_eq!(mode & 0o007, 0, "{} is mode {mode:03o}", f.display());
    }
    let mgmt = mgmt_file(&settings);
    // As an unprivileged user (where this test runs as root, as in CI): the write that locked
    // every client out is refused by the kernel.
    // SAFETY: geteuid has no preconditions and cannot fail.
    let as_root = unsafe { libc::geteuid() } == 0;
    if as_root {
        let out = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("printf '\\377\\377' > '{}'", mgmt.display()))
            .uid(NOBODY)
            .gid(NOBODY)
            .output()
            .unwrap();
        assert!(
            !out.status.success(),
            "user {NOBODY} wrote {}",
            mgmt.display()
        );
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("Permission denied"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // A node still starts: nothing was written.
        Ipc::open(&settings, "after-attempt").unwrap();
        // Another user's file that anyone may write (planted before the deployment, or left
        // by another iceoryx2 program): refused, naming it.
        std::fs::set_permissions(&mgmt, std::fs::Permissions::from_mode(0o666)).unwrap();
        std::os::unix::fs::chown(&mgmt, Some(NOBODY), Some(NOBODY)).unwrap();
        let e = Ipc::open(&settings, "planted").unwrap_err().to_string();
        assert!(
            e.contains(&mgmt.display().to_string()) && e.contains("any local user"),
            "{e}"
        );
        std::os::unix::fs::chown(&mgmt, Some(0), Some(0)).unwrap();
    } else {
        eprintln!("not root: the checks as another user were not run");
    }
    drop(_publisher);
    drop(ipc);
    let _ = std::fs::remove_dir_all(root);
    let _ = Ipc::remove_namespace_files(&settings);
}
