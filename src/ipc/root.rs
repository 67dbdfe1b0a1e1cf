//! The iceoryx2 root directory (`global.root-path`, holding `services/` and `nodes/`), looked
//! at before every node is created ([`super::services::create_node`]):
//!
//! * [`check`]: who may change it. A root (or its `services/` or `nodes/` folder, or a parent
//!   folder) owned by another user than the running one or root, or writable by group or
//!   others without the sticky bit, lets that user delete the files of a running controller
//!   and cut `status`, `stop` and `rearm` off from it. [`RootCheck`] says whether that
//!   refuses the start or prints one warning. iceoryx2 0.10 itself creates the root and
//!   `services/` with mode 0750 and `nodes/` with 0755 (0777 only with its `dev_permissions`
//!   feature, which ehactl does not enable), below `/tmp` (1777): that default passes. A
//!   folder the running user cannot enter or write is named ([`RootError::PermissionDenied`])
//!   instead of iceoryx2's `NodeCreationFailure::InternalError`.
//! * [`clean`]: what processes killed mid-setup left behind. iceoryx2 cleans a dead node
//!   only when its monitor says dead and its details file is there; a process killed while
//!   creating its node, or while cleaning another one, or between a service's first file and
//!   its contents, or between creating a shared-memory segment and sizing it, leaves files
//!   that no later start removes (one makes every later open of that service fail with
//!   `HangsInCreation`, an empty segment makes iceoryx2 wait for ever). [`clean`] removes
//!   them: see [`Cleaned`] for each kind and the rule that proves its owner dead, also while
//!   other processes start on the same root.
//!
//! Neither runs on a real-time path: they read directories and remove files.

use std::fmt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use iceoryx2::node::{DeadNodeView, NodeDetails, NodeView};
use iceoryx2::prelude::{
    CallbackProgression, Config, LogLevel, Node, NodeState, SemanticString, ipc, set_log_level,
    set_log_level_from_env_or,
};
use serde::{Deserialize, Serialize};

use super::sys::{euid, may_write};

/// What [`check`] does with a root another user can change (`ipc.root_check`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RootCheck {
    /// Refuse to create the node (the process exits 1 with the message). Default.
    #[default]
    Refuse,
    /// Print the message once on stderr and go on.
    Warn,
}

/// Why the root cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RootError {
    /// Another user can change the root or one of its folders (`ipc.root_check = "refuse"`).
    #[error(
        "iceoryx2 root {path}: owned by uid {uid}, mode {mode:04o}: {problem}; another user \
         could delete the services of a running controller. {remedy}, or set \
         ipc.root_check = \"warn\""
    )]
    Unsafe {
        /// The folder.
        path: String,
        /// Its owner.
        uid: u32,
        /// Its mode bits (permissions and sticky bit).
        mode: u32,
        /// What is wrong.
        problem: &'static str,
        /// What to do.
        remedy: String,
    },
    /// The running user may not enter or write a folder iceoryx2 needs.
    #[error(
        "iceoryx2 root: permission denied on {path} (owned by uid {uid}, mode {mode:04o}; this \
         process runs as uid {euid}): run as the user who owns it, or give this run its own \
         ipc.root_path"
    )]
    PermissionDenied {
        /// The folder.
        path: String,
        /// Its owner.
        uid: u32,
        /// Its mode bits.
        mode: u32,
        /// The running (effective) user.
        euid: u32,
    },
}

/// Whether process `pid` exists (a zombie counts as gone).
fn process_exists(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the command in parentheses, which may itself hold ')'.
        Ok(s) => s
            .rsplit_once(')')
            .is_some_and(|(_, rest)| !rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

fn text(p: &iceoryx2::prelude::Path) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(p.as_bytes()).into_owned())
}

/// The folders iceoryx2 uses for `config`: the root, its `services/` and `nodes/`.
fn folders(config: &Config) -> [PathBuf; 3] {
    [
        text(config.global.root_path()),
        text(&config.global.service_dir()),
        text(&config.global.node_dir()),
    ]
}

/// What is wrong with a folder another user could change; `None` when it is fine.
fn unsafe_bits(meta: &std::fs::Metadata, me: u32) -> Option<(&'static str, String)> {
    let mode = meta.mode() & 0o7777;
    if meta.uid() != me && meta.uid() != 0 {
        return Some((
            "owned by another user",
            format!(
                "remove it (as that user or root) so iceoryx2 creates it for uid {me}, or chown it to uid {me}"
            ),
        ));
    }
    if mode & 0o022 != 0 && mode & 0o1000 == 0 {
        return Some((
            "writable by group or others without the sticky bit",
            "chmod go-w it (iceoryx2 creates it 0750)".to_owned(),
        ));
    }
    None
}

/// Checks the root of `config` and every parent folder, before a node is created; `Ok` with
/// the warning to print when `mode` is [`RootCheck::Warn`] and a folder is unsafe. A folder
/// the running user cannot enter or write is refused in both modes (iceoryx2 would fail).
pub fn check(config: &Config, mode: RootCheck) -> Result<Option<String>, RootError> {
    let me = euid();
    let [root, services, nodes] = folders(config);
    let mut unsafe_found = None;
    let mut note = |path: &Path, meta: &std::fs::Metadata| {
        if unsafe_found.is_none()
            && let Some((problem, remedy)) = unsafe_bits(meta, me)
        {
            unsafe_found = Some(RootError::Unsafe {
                path: path.display().to_string(),
                uid: meta.uid(),
                mode: meta.mode() & 0o7777,
                problem,
                remedy,
            });
        }
    };
    // The parents of the root, up to `/`, and the nearest existing one, which iceoryx2 must
    // be able to create the root in.
    let mut first_existing = None;
    for parent in root.ancestors().skip(1) {
        if let Ok(meta) = std::fs::metadata(parent) {
            first_existing.get_or_insert(parent.to_path_buf());
            note(parent, &meta);
        }
    }
    let mut need_write = Vec::new();
    let mut root_exists = false;
    for dir in [&root, &services, &nodes] {
        if let Ok(meta) = std::fs::metadata(dir) {
            root_exists |= dir == &root;
            note(dir, &meta);
            need_write.push(dir.clone());
        }
    }
    if !root_exists && let Some(p) = first_existing {
        need_write.push(p);
    }
    for dir in need_write {
        if !may_write(&dir) {
            let meta = std::fs::metadata(&dir).ok();
            return Err(RootError::PermissionDenied {
                path: dir.display().to_string(),
                uid: meta.as_ref().map_or(0, |m| m.uid()),
                mode: meta.as_ref().map_or(0, |m| m.mode() & 0o7777),
                euid: me,
            });
        }
    }
    match (unsafe_found, mode) {
        (None, _) => Ok(None),
        (Some(e), RootCheck::Refuse) => Err(e),
        (Some(e), RootCheck::Warn) => Ok(Some(format!("warning: {e}"))),
    }
}

/// After a failed node creation: the folder the running user may not write, if there is one.
pub fn permission_problem(config: &Config) -> Option<RootError> {
    let me = euid();
    folders(config).into_iter().find_map(|dir| {
        let meta = std::fs::metadata(&dir).ok()?;
        (!may_write(&dir)).then(|| RootError::PermissionDenied {
            path: dir.display().to_string(),
            uid: meta.uid(),
            mode: meta.mode() & 0o7777,
            euid: me,
        })
    })
}

/// What [`clean`] removed (and could not), by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cleaned {
    /// Unfinished service files: a `*.service` file still in its creation mode (owner
    /// writable; finished ones are read-only), whose service no living node has a tag for. Its creator was killed
    /// between creating it and writing it; every later open of that service would wait the
    /// creation timeout and fail with `HangsInCreation`, and the dead creator's own clean-up
    /// fails on it.
    pub unfinished_services: u32,
    /// Dead nodes iceoryx2 removes itself (`try_remove_stale_resources`): their ports leave
    /// every service, services they alone held are removed, their files go.
    pub dead_nodes: u32,
    /// Dead nodes iceoryx2 cannot remove: a process killed while creating its node (a node
    /// folder without a monitor, or a monitor still in its starting state) whose id and
    /// details (once written) both name a process that no longer exists, or a node whose details or folder a killed cleaner
    /// had already removed. Their services are first left through iceoryx2 with this root's
    /// config; then their files are removed.
    pub half_nodes: u32,
    /// Listener sockets in the root whose port id names a process that no longer exists:
    /// the listener was killed before its port tag was written, so no clean-up knew of it.
    pub event_sockets: u32,
    /// Unfinished shared-memory segments: a service's dynamic config or a connection (in
    /// `/dev/shm`, named by an id of a service file or port tag in this root) still 0 bytes
    /// long and open in no process. Its creator was killed between creating it and sizing
    /// it; iceoryx2 0.10 waits without end for such a segment to get a size (as root, who
    /// may open its write-only creation mode), so the clean-up of the dead node that used it
    /// and every open of its service would hang. A live creator keeps the segment open from
    /// its creation until it is sized, hence the proof.
    pub unfinished_segments: u32,
    /// Tags still in their creation mode in the folder of a dead node: it was killed while
    /// writing a port or service tag, before it made anything that tag names. iceoryx2 skips
    /// such tags, removes the details and then fails on the folder that is not empty.
    pub unfinished_tags: u32,
    /// Dead nodes that could not be removed (permissions, or another process is cleaning
    /// them now); left for a later start.
    pub failed: u32,
}

impl Cleaned {
    /// Whether nothing was found.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

impl fmt::Display for Cleaned {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} dead node(s), {} half-created or half-cleaned node(s), {} unfinished service \
             file(s), {} stale listener socket(s)",
            self.dead_nodes, self.half_nodes, self.unfinished_services, self.event_sockets
        )?;
        if self.unfinished_segments > 0 || self.unfinished_tags > 0 {
            write!(
                f,
                ", {} unfinished shared-memory segment(s), {} unfinished tag(s)",
                self.unfinished_segments, self.unfinished_tags
            )?;
        }
        if self.failed > 0 {
            write!(f, "; {} dead node(s) left (not removable now)", self.failed)?;
        }
        Ok(())
    }
}

/// The names in `dir` (empty if it cannot be read).
fn names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The process id in a node's details file, if it can be read.
fn details_pid(details: &Path) -> Option<u32> {
    let t = std::fs::read_to_string(details).ok()?;
    let v: toml::Table = toml::from_str(&t).ok()?;
    u32::try_from(v.get("process")?.as_integer()?).ok()
}

/// The process that made an iceoryx2 0.10 id (node or port): its `UniqueSystemId` is
/// `repr(C)` seconds, nanoseconds, pid, counter, read as one little-endian `u128`.
fn id_pid(id: u128) -> u32 {
    (id >> 64) as u32
}

/// Where glibc's `shm_open` keeps POSIX shared memory: iceoryx2's dynamic service configs,
/// connections and data segments (named `{prefix}{type hash}_{id}{suffix}`, for every root).
const SHM_DIR: &str = "/dev/shm";

/// A service's unique id, from its static config file (`[unique_service_id]`: the two
/// halves of iceoryx2 0.10's `UniqueId`, `repr(C)` payload then unique value, read as one
/// little-endian `u128`); the number in its dynamic config's segment name.
fn service_id(file: &Path) -> Option<u128> {
    let t = std::fs::read_to_string(file).ok()?;
    let v: toml::Table = toml::from_str(&t).ok()?;
    let id = v.get("unique_service_id")?.as_table()?;
    let half = |k: &str| u64::try_from(id.get(k)?.as_integer()?).ok();
    Some((u128::from(half("unique_value")?) << 64) | u128::from(half("payload_value")?))
}

/// Which of `wanted` some process has open, by its file descriptors in `/proc`; `None` when
/// a process could not be looked at (then none is proven closed).
fn held_open(wanted: &[PathBuf]) -> Option<Vec<PathBuf>> {
    let mut held = Vec::new();
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        if !e.file_name().as_bytes().iter().all(u8::is_ascii_digit) {
            continue;
        }
        let fds = match std::fs::read_dir(e.path().join("fd")) {
            Ok(fds) => fds,
            // It ended meanwhile.
            Err(err) if err.kind() == std::io::ErrorKind::NotFound => continue,
            Err(_) => return None,
        };
        for fd in fds.flatten() {
            if let Ok(target) = std::fs::read_link(fd.path())
                && wanted.contains(&target)
                && !held.contains(&target)
            {
                held.push(target);
            }
        }
    }
    Some(held)
}

/// The id numbers at the end of an iceoryx2 segment name without prefix and suffix
/// (`{type hash}_{id}` or `{type hash}_{sender}_{receiver}`), last first.
fn trailing_ids(rest: &str, n: usize) -> Option<Vec<u128>> {
    let ids: Vec<u128> = rest
        .rsplit('_')
        .take(n)
        .map_while(|p| p.parse().ok())
        .collect();
    (ids.len() == n && rest.matches('_').count() >= n).then_some(ids)
}

/// Removes what dead processes left in the root of `config` (see [`Cleaned`]). Call before
/// creating this process's node. iceoryx2's own log is lowered to errors meanwhile, so that
/// its per-file warnings about what is being removed do not reach stderr; the caller prints
/// one line with the result instead.
///
/// Every rule holds while other processes start on the same root: a live process is never
/// taken for dead (its monitor, or its process id, or its open descriptor says so), and
/// what a live process is still creating is left alone.
pub fn clean(config: &Config) -> Cleaned {
    let mut out = Cleaned::default();
    let [root_dir, services_dir, nodes_dir] = folders(config);
    let g = &config.global;
    let prefix = String::from_utf8_lossy(g.prefix.as_bytes()).into_owned();
    let suffix =
        |s: &iceoryx2::prelude::FileName| String::from_utf8_lossy(s.as_bytes()).into_owned();
    let (service_suffix, tag_suffix, port_tag_suffix, monitor_suffix, details_suffix) = (
        suffix(&g.service.static_config_storage_suffix),
        suffix(&g.node.service_tag_suffix),
        suffix(&g.node.port_tag_suffix),
        suffix(&g.node.monitor_suffix),
        suffix(&g.node.static_config_suffix),
    );
    let (dynamic_suffix, connection_suffix) = (
        suffix(&g.service.dynamic_config_storage_suffix),
        suffix(&g.service.connection_suffix),
    );

    // Unfinished service files are read before the nodes are listed: a creator writes its
    // service tag before the file, so a living creator is listed alive below.
    let mut unfinished = Vec::new();
    let mut service_ids = Vec::new();
    for n in names(&services_dir) {
        let Some(hash) = n
            .strip_prefix(&prefix)
            .and_then(|r| r.strip_suffix(&service_suffix))
        else {
            continue;
        };
        let p = services_dir.join(&n);
        let Ok(m) = std::fs::symlink_metadata(&p) else {
            continue;
        };
        if !m.is_file() {
            continue;
        }
        if m.mode() & 0o200 != 0 {
            unfinished.push((p, hash.to_owned()));
        } else if let Some(id) = service_id(&p) {
            service_ids.push(id);
        }
    }

    // Zero-byte segments of this root's services and ports, this user's. A creator holds
    // its segment open from `shm_open` until it has sized it, so one open nowhere (looked
    // at after it was seen empty) and still empty afterwards has a dead creator.
    let port_ids: Vec<u128> = names(&nodes_dir)
        .iter()
        .flat_map(|node| names(&nodes_dir.join(node)))
        .filter_map(|n| {
            n.strip_prefix(&prefix)?
                .strip_suffix(&port_tag_suffix)?
                .parse()
                .ok()
        })
        .collect();
    let me = euid();
    let empty = |p: &Path| {
        std::fs::symlink_metadata(p).is_ok_and(|m| m.is_file() && m.len() == 0 && m.uid() == me)
    };
    let segments: Vec<PathBuf> = names(Path::new(SHM_DIR))
        .into_iter()
        .filter(|n| {
            let Some(rest) = n.strip_prefix(&prefix) else {
                return false;
            };
            if let Some(r) = rest.strip_suffix(&dynamic_suffix) {
                trailing_ids(r, 1).is_some_and(|ids| service_ids.contains(&ids[0]))
            } else if let Some(r) = rest.strip_suffix(&connection_suffix) {
                trailing_ids(r, 2).is_some_and(|ids| ids.iter().any(|i| port_ids.contains(i)))
            } else {
                false
            }
        })
        .map(|n| Path::new(SHM_DIR).join(n))
        .filter(|p| empty(p))
        .collect();

    let mut alive = Vec::new();
    let mut dead: Vec<DeadNodeView<ipc::Service>> = Vec::new();
    let mut listed_dead = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Alive(v) => alive.push(v.id().value()),
            NodeState::Dead(v) => {
                listed_dead.push(v.id().value());
                dead.push(v);
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });

    set_log_level(LogLevel::Error);
    for (path, hash) in unfinished {
        let tag = format!("{prefix}{hash}{tag_suffix}");
        let in_use = alive
            .iter()
            .any(|id| nodes_dir.join(id.to_string()).join(&tag).exists());
        if !in_use && std::fs::remove_file(&path).is_ok() {
            out.unfinished_services += 1;
        }
    }

    // A process stuck opening such a segment (one that started before it was found) holds
    // it for a few microseconds of every millisecond: look again a few times. A live creator
    // holds it throughout, so one look that finds it open nowhere is the proof.
    let mut left = segments;
    for _ in 0..5 {
        let Some(held) = held_open(&left) else {
            break;
        };
        left.retain(|p| {
            if held.contains(p) {
                return true;
            }
            if empty(p) && std::fs::remove_file(p).is_ok() {
                out.unfinished_segments += 1;
            }
            false
        });
        if left.is_empty() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }

    let details_of = |id: u128| {
        nodes_dir
            .join(id.to_string())
            .join(format!("{prefix}node{details_suffix}"))
    };
    for node in dead {
        let id = *node.id();
        // The monitor says dead: nothing writes these tags any more.
        let folder = nodes_dir.join(id.value().to_string());
        for n in names(&folder) {
            let tag = n.ends_with(&tag_suffix) || n.ends_with(&port_tag_suffix);
            let p = folder.join(&n);
            if tag
                && std::fs::symlink_metadata(&p).is_ok_and(|m| m.is_file() && m.mode() & 0o200 != 0)
                && std::fs::remove_file(&p).is_ok()
            {
                out.unfinished_tags += 1;
            }
        }
        let complete = details_of(id.value()).is_file();
        let result = if complete {
            node.try_remove_stale_resources()
        } else {
            // Without its details file iceoryx2 would clean with its global config, which
            // is not this root: hand it this root's config.
            DeadNodeView::<ipc::Service>::__internal_try_remove_stale_resources(
                id,
                NodeDetails::__internal_new(&None, config),
            )
        };
        use iceoryx2::node::NodeCleanupFailure as F;
        match result {
            Ok(()) if complete => out.dead_nodes += 1,
            Ok(()) => out.half_nodes += 1,
            Err(F::ResourcesAlreadyCleanedUp) => {}
            Err(_) if !complete => {
                // Its folder is gone or unreadable: only the monitor files are left, and
                // the monitor said dead (its lock is free).
                if remove_node_files(&nodes_dir, &prefix, &monitor_suffix, id.value()) {
                    out.half_nodes += 1;
                } else {
                    out.failed += 1;
                }
            }
            Err(_) => out.failed += 1,
        }
    }

    // Nodes iceoryx2 does not list as alive or dead: a folder without a monitor, or a monitor
    // still starting. Removed when the process they name is gone.
    let mut others: Vec<u128> = names(&nodes_dir)
        .iter()
        .filter_map(|n| {
            let id = n.strip_prefix(&prefix).unwrap_or(n);
            let id = id.split('.').next().unwrap_or(id);
            id.parse::<u128>().ok()
        })
        .filter(|id| !alive.contains(id) && !listed_dead.contains(id))
        .collect();
    others.sort_unstable();
    others.dedup();
    for id in others {
        // The node's id names the process as this `/proc` numbers it (iceoryx2 takes the
        // host's pid); the details, once written, as the process itself sees it (they differ
        // in a pid namespace). Both must be gone.
        let gone = !process_exists(id_pid(id))
            && details_pid(&details_of(id)).is_none_or(|pid| !process_exists(pid));
        if gone && remove_node_files(&nodes_dir, &prefix, &monitor_suffix, id) {
            out.half_nodes += 1;
        }
    }

    // Listener sockets (`{prefix}{port id}{event suffix}` in the root) of a process killed
    // before it wrote the port's tag, which iceoryx2's clean-up goes by.
    let event_suffix = suffix(&g.service.event_connection_suffix);
    for n in names(&root_dir) {
        let Some(id) = n
            .strip_prefix(&prefix)
            .and_then(|r| r.strip_suffix(&event_suffix))
            .and_then(|r| r.parse::<u128>().ok())
        else {
            continue;
        };
        if !process_exists(id_pid(id)) && std::fs::remove_file(root_dir.join(&n)).is_ok() {
            out.event_sockets += 1;
        }
    }
    set_log_level_from_env_or(LogLevel::Info);
    out
}

/// Removes node `id`'s folder and monitor files; whether anything was there and all went.
fn remove_node_files(nodes_dir: &Path, prefix: &str, monitor_suffix: &str, id: u128) -> bool {
    let mut found = false;
    let mut ok = true;
    let dir = nodes_dir.join(id.to_string());
    if dir.exists() {
        found = true;
        ok &= std::fs::remove_dir_all(&dir).is_ok();
    }
    for tail in ["", "_owner_lock", "_context"] {
        let p = nodes_dir.join(format!("{prefix}{id}{monitor_suffix}{tail}"));
        if p.exists() {
            found = true;
            ok &= std::fs::remove_file(&p).is_ok();
        }
    }
    found && ok
}
