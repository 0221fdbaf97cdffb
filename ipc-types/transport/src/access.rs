//! Who may write a namespace's shared-memory files. iceoryx2 creates its per-namespace
//! node-management segment (`sono_<ns>_..._node.<version>.global_mgmt`) writable by every local
//! user; 16 bytes written into it keep every later node of the namespace from starting (the
//! estop client included). Every [`crate::Ipc::open`] takes the other users' rights off the
//! namespace's files it owns, and refuses a file another user owns and anyone may write (one
//! planted before the deployment started).

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Where `shm_open` puts its segments on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// A namespace file another user could write, and why it is not ours to fix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Unsafe {
    /// The file.
    pub path: PathBuf,
    /// Its permission bits.
    pub mode: u32,
    /// Its owner.
    pub uid: u32,
}

impl core::fmt::Display for Unsafe {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} (mode {:03o}, owner uid {}) can be written by any local user, and is not this \
             user's to fix: remove it (as its owner or root) before starting",
            self.path.display(),
            self.mode,
            self.uid
        )
    }
}

/// Takes the other users' rights off the files in `dir` whose names start with `prefix` and
/// that `euid` owns; returns how many it changed, or the first file owned by another user that
/// everyone may write. A file that vanishes meanwhile is passed over.
pub fn restrict_namespace_files(dir: &Path, prefix: &str, euid: u32) -> Result<usize, Unsafe> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(0);
    };
    let mut changed = 0;
    for entry in entries.flatten() {
        if !entry
            .file_name()
            .to_str()
            .is_some_and(|n| n.starts_with(prefix))
        {
            continue;
        }
        let path = entry.path();
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let mode = meta.mode() & 0o777;
        if mode & 0o007 == 0 || (meta.file_type().is_symlink() && meta.uid() == euid) {
            continue;
        }
        if meta.uid() == euid {
            // Our own file: the deployment's group keeps its rights, the others lose theirs.
            if std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & !0o007))
                .is_ok()
            {
                changed += 1;
            }
        } else if mode & 0o002 != 0 {
            return Err(Unsafe {
                path,
                mode,
                uid: meta.uid(),
            });
        }
    }
    Ok(changed)
}
