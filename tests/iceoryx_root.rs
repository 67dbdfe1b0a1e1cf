//! The iceoryx2 root directory (ipc::root): what processes killed mid-setup leave in it is
//! removed by the next start, a root another user can change is refused (or warned about),
//! and a user without permission is told which folder. Real processes over real iceoryx2,
//! each test with its own `ipc.root_path` and prefix.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{ehactl, ok, scratch};

/// `config/rig.toml` with an `[ipc]` section for `root` (and `extra` keys) written to `dir`.
fn config(dir: &Path, root: &Path, extra: &str) -> PathBuf {
    let mut text = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    let prefix = ehactl::orchestrate::unique_prefix("ioxroot", "t");
    text.push_str(&format!(
        "\n[ipc]\nroot_path = \"{}/\"\nprefix = \"{prefix}\"\n{extra}",
        root.display()
    ));
    // iceoryx2's own config as shipped (without it iceoryx2 warns that it uses defaults).
    std::fs::create_dir_all(dir.join("config")).unwrap();
    std::fs::copy(
        common::root().join("config/iceoryx2.toml"),
        dir.join("config/iceoryx2.toml"),
    )
    .unwrap();
    let p = dir.join("rig.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Every path under `root`, relative and sorted (empty if it does not exist).
fn tree(root: &Path) -> Vec<String> {
    fn walk(base: &Path, dir: &Path, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            out.push(p.strip_prefix(base).unwrap().display().to_string());
            if e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                walk(base, &p, out);
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

/// A lockstep demo on `cfg`, 0.2 s; its stdout, stderr and both children's logs.
/// A short lockstep demo without a recorder: these cases are about what the controller's and
/// the plant's starts and kills leave in the root (the recorder's are `tests/recording.rs`'s).
fn demo(dir: &Path, cfg: &Path, out: &str) -> (std::process::Output, String) {
    let o = ehactl(
        &[
            "demo",
            "--no-record",
            "--mode",
            "lockstep",
            "--duration",
            "0.2s",
            "--out",
            out,
            "--config",
            cfg.to_str().unwrap(),
        ],
        dir,
    );
    let mut text = String::from_utf8_lossy(&o.stdout).into_owned();
    text.push_str(&String::from_utf8_lossy(&o.stderr));
    for log in ["controller/controller.log", "plant/plant.log"] {
        text.push_str(&std::fs::read_to_string(dir.join(out).join(log)).unwrap_or_default());
    }
    (o, text)
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Starts `roles[i % 2]` for each `i` of `starts` and kills it once its setup has written
/// `1 + i % 8` entries more than the root held (node files, service files, tags), or when it
/// stops changing the root; how many kills left the root other than `clean`.
fn kill_starts(
    dir: &Path,
    root: &Path,
    cfg: &Path,
    starts: std::ops::Range<usize>,
    clean: &[String],
) -> usize {
    let mut dirty_after = 0;
    for i in starts {
        let role = if i % 2 == 0 { "controller" } else { "plant" };
        let before = tree(root).len();
        let mut child = Command::new(env!("CARGO_BIN_EXE_ehactl"))
            .args([
                role,
                "--config",
                cfg.to_str().unwrap(),
                "--mode",
                "lockstep",
            ])
            .args(["--out", &format!("killed/{i}")])
            .current_dir(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let want = before + 1 + i % 8;
        let give_up = Instant::now() + Duration::from_secs(1);
        while tree(root).len() < want && Instant::now() < give_up {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        child.kill().unwrap_or(());
        child.wait().unwrap();
        if tree(root) != clean {
            dirty_after += 1;
        }
    }
    dirty_after
}

#[test]
fn thirty_starts_killed_mid_setup_leave_the_root_as_a_clean_run_does() {
    let dir = scratch("iox-root-kills");
    let root = dir.join("root");
    let cfg = config(&dir, &root, "");

    let (o, _) = demo(&dir, &cfg, "clean");
    ok(&o);
    let clean = tree(&root);
    assert_eq!(
        clean,
        ["nodes", "services"],
        "a clean run leaves its folders only"
    );

    let dirty_after = kill_starts(&dir, &root, &cfg, 0..30, &clean);
    assert!(
        dirty_after > 0,
        "no kill left anything behind: the test did not exercise the clean-up"
    );

    let (o, text) = demo(&dir, &cfg, "after");
    ok(&o);
    assert_eq!(tree(&root), clean, "the root after the final run");
    assert!(
        !text.contains("[W]"),
        "the final run printed an iceoryx2 warning:\n{text}"
    );
    // What the last kill left was removed and reported on one line.
    let reports: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("ipc: cleaned the iceoryx2 root"))
        .collect();
    assert!(reports.len() <= 2, "one line per process: {reports:?}");
}

/// Runs a lockstep controller (it needs no plant to get past node creation: it is refused
/// before, or it waits for the first sensor frame and is killed).
fn controller_start(dir: &Path, cfg: &Path) -> (bool, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(["controller", "--config", cfg.to_str().unwrap()])
        .args(["--mode", "lockstep", "--out", "ctl"])
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let give_up = Instant::now() + Duration::from_secs(2);
    let mut exited = None;
    while Instant::now() < give_up {
        if let Some(s) = child.try_wait().unwrap() {
            exited = Some(s);
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if exited.is_none() {
        child.kill().unwrap_or(());
    }
    let o = child.wait_with_output().unwrap();
    let mut text = String::from_utf8_lossy(&o.stdout).into_owned();
    text.push_str(&String::from_utf8_lossy(&o.stderr));
    (exited.is_some_and(|s| !s.success()), text)
}

#[test]
fn a_world_writable_root_is_refused_with_the_reason_or_warned_about_and_used() {
    let dir = scratch("iox-root-0777");
    let root = dir.join("root");
    std::fs::create_dir(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();

    let strict = config(&dir, &root, "");
    let (refused, text) = controller_start(&dir, &strict);
    assert!(refused, "a 0777 root was used:\n{text}");
    for part in [
        root.display().to_string().as_str(),
        "mode 0777",
        "writable by group or others without the sticky bit",
        "chmod go-w",
    ] {
        assert!(text.contains(part), "{part:?} missing in:\n{text}");
    }
    assert_eq!(tree(&root), Vec::<String>::new(), "refused before any file");

    let lenient = config(&dir, &root, "root_check = \"warn\"\n");
    let (o, text) = demo(&dir, &lenient, "warned");
    ok(&o);
    assert!(
        text.contains("warning: iceoryx2 root") && text.contains("mode 0777"),
        "{text}"
    );
}

#[test]
fn a_root_owned_by_another_user_is_refused_or_warned_about_and_used() {
    if !is_root() {
        eprintln!("skipped: chown needs root");
        return;
    }
    let dir = scratch("iox-root-other-owner");
    let root = dir.join("root");
    std::fs::create_dir(&root).unwrap();
    std::os::unix::fs::chown(&root, Some(65534), Some(65534)).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o750)).unwrap();

    let strict = config(&dir, &root, "");
    let (refused, text) = controller_start(&dir, &strict);
    assert!(refused, "a root owned by uid 65534 was used:\n{text}");
    for part in [
        root.display().to_string().as_str(),
        "owned by uid 65534",
        "mode 0750",
        "owned by another user",
    ] {
        assert!(text.contains(part), "{part:?} missing in:\n{text}");
    }

    let lenient = config(&dir, &root, "root_check = \"warn\"\n");
    let (o, text) = demo(&dir, &lenient, "warned");
    ok(&o);
    assert!(text.contains("owned by uid 65534"), "{text}");
}

#[test]
fn a_user_without_permission_is_told_which_folder() {
    if !is_root() || !Path::new("/usr/bin/setpriv").exists() {
        eprintln!("skipped: needs root and setpriv");
        return;
    }
    let dir = scratch("iox-root-denied");
    let root = dir.join("root");
    let cfg = config(&dir, &root, "");
    let (o, _) = demo(&dir, &cfg, "made-by-root");
    ok(&o);

    let o = Command::new("/usr/bin/setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "status",
            "--config",
            cfg.to_str().unwrap(),
            "--timeout-s",
            "1",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains(&format!("permission denied on {}/", root.display())),
        "{text}"
    );
    assert!(text.contains("runs as uid 65534"), "{text}");
    assert!(!text.contains("InternalError"), "{text}");
}

#[test]
fn the_clean_up_of_a_later_start_leaves_a_running_controller_alone() {
    let dir = scratch("iox-root-live");
    let root = dir.join("root");
    let cfg = config(&dir, &root, "");
    let mut controller = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(["controller", "--config", cfg.to_str().unwrap()])
        .args(["--mode", "lockstep", "--out", "ctl"])
        .current_dir(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Three operator starts on the same root, each cleaning it first; the controller's node
    // and services must stay usable throughout.
    let mut answers = Vec::new();
    for _ in 0..3 {
        let o = ehactl(
            &[
                "status",
                "--config",
                cfg.to_str().unwrap(),
                "--timeout-s",
                "5",
            ],
            &dir,
        );
        answers.push((
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        ));
    }
    let alive = controller.try_wait().unwrap().is_none();
    controller.kill().unwrap_or(());
    controller.wait().unwrap();
    assert!(alive, "the controller ended while others cleaned the root");
    for (ok, stderr) in &answers {
        assert!(ok, "status failed: {stderr}");
        assert!(
            !stderr.contains("ipc: cleaned"),
            "a live node was cleaned: {stderr}"
        );
    }
}

#[test]
fn four_demos_started_at_once_on_one_root_each_succeed_while_all_clean_it() {
    let dir = scratch("iox-root-parallel");
    let root = dir.join("root");
    let cfg = config(&dir, &root, "");
    let (o, _) = demo(&dir, &cfg, "clean");
    ok(&o);
    let clean = tree(&root);

    // Each round: killed starts leave dead and half-made nodes, services and tags; then four
    // demos (each its own prefix, one root) start together, so eight processes clean the same
    // leftovers while the others create their nodes, services and ports. None may take a
    // live peer's files for dead.
    for round in 0..3 {
        kill_starts(&dir, &root, &cfg, round * 8..round * 8 + 8, &clean);
        let runs: Vec<_> = (0..4)
            .map(|k| {
                let (dir, cfg) = (dir.clone(), cfg.clone());
                std::thread::spawn(move || demo(&dir, &cfg, &format!("par/{round}-{k}")))
            })
            .collect();
        for (k, run) in runs.into_iter().enumerate() {
            let (o, text) = run.join().unwrap();
            assert!(o.status.success(), "round {round}, demo {k}:\n{text}");
            assert!(
                !text.contains("[W]"),
                "round {round}, demo {k} printed an iceoryx2 warning:\n{text}"
            );
        }
        assert_eq!(tree(&root), clean, "the root after round {round}");
    }
}

/// The number in the name of a service's dynamic-config segment: its unique id, from the
/// `[unique_service_id]` table of its static config (`unique_value` high, `payload_value` low).
fn service_id(static_config: &str) -> u128 {
    let table = static_config
        .split("[unique_service_id]")
        .nth(1)
        .expect("a unique_service_id table");
    let value = |key: &str| -> u128 {
        table
            .lines()
            .find_map(|l| {
                l.strip_prefix(key)?
                    .trim()
                    .strip_prefix('=')?
                    .trim()
                    .parse()
                    .ok()
            })
            .unwrap_or_else(|| panic!("{key} in {table}"))
    };
    (value("unique_value") << 64) | value("payload_value")
}

#[test]
fn a_segment_left_empty_and_a_tag_left_unfinished_by_killed_starts_do_not_stop_the_next() {
    let dir = scratch("iox-root-empty-segment");
    let root = dir.join("root");
    let cfg = config(&dir, &root, "");
    let (o, _) = demo(&dir, &cfg, "clean");
    ok(&o);
    let clean = tree(&root);

    // A lockstep controller with all its services up (it answers `status` while it waits for
    // its first sensor frame), killed there.
    let mut controller = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(["controller", "--config", cfg.to_str().unwrap()])
        .args(["--mode", "lockstep", "--out", "ctl"])
        .current_dir(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let status = ehactl(
        &[
            "status",
            "--config",
            cfg.to_str().unwrap(),
            "--timeout-s",
            "10",
        ],
        &dir,
    );
    // Both its nodes up (the parameter thread opens its own once the loop's ports are open),
    // so the kill leaves two dead nodes, not a half-made one.
    let give_up = Instant::now() + Duration::from_secs(10);
    while Instant::now() < give_up
        && !std::fs::read_dir(root.join("nodes"))
            .unwrap()
            .flatten()
            .any(|e| {
                std::fs::read_to_string(e.path().join("iox2_node.details"))
                    .is_ok_and(|t| t.contains("name = \"controller-params\""))
            })
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(200));
    controller.kill().unwrap();
    controller.wait().unwrap();
    ok(&status);

    // What a start killed between creating a service's dynamic config and sizing it leaves:
    // the segment, 0 bytes long, still in its creation mode (write-only). iceoryx2 0.10 waits
    // for it to get a size without end, so the clean-up of the dead controller hung.
    // One of the loop's own services (the controller process has a second node, its
    // parameter thread's, with services of its own).
    let service = std::fs::read_dir(root.join("services"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.extension().is_some_and(|x| x == "service")
                && std::fs::read_to_string(p).is_ok_and(|t| t.contains("/sensor\""))
        })
        .expect("the dead controller's sensor service");
    let id = service_id(&std::fs::read_to_string(&service).unwrap());
    let segment = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .ends_with(&format!("_{id}.dynamic"))
        })
        .unwrap_or_else(|| panic!("the dynamic config of {}", service.display()));
    std::fs::OpenOptions::new()
        .write(true)
        .open(&segment)
        .unwrap()
        .set_len(0)
        .unwrap();
    std::fs::set_permissions(&segment, std::fs::Permissions::from_mode(0o200)).unwrap();
    // And what a start killed while writing a port tag leaves: the tag, still owner-writable.
    // iceoryx2 skips it, removes the node's details and then fails on the folder.
    // The loop's node (the parameter thread's has a folder of its own).
    let node = std::fs::read_dir(root.join("nodes"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.is_dir()
                && std::fs::read_to_string(p.join("iox2_node.details"))
                    .is_ok_and(|t| t.contains("name = \"controller\""))
        })
        .expect("the dead controller's node folder");
    let tag = node.join("iox2_158456568306478053121578777468.port_tag");
    std::fs::write(&tag, b"").unwrap();
    std::fs::set_permissions(&tag, std::fs::Permissions::from_mode(0o600)).unwrap();

    let (o, text) = demo(&dir, &cfg, "after");
    ok(&o);
    assert_eq!(tree(&root), clean, "the root after the next run:\n{text}");
    assert!(
        !text.contains("[W]"),
        "the next run printed an iceoryx2 warning:\n{text}"
    );
    assert!(text.contains("1 unfinished tag(s)"), "{text}");
    // Only root opens a write-only segment (and waits on it); any other user is refused and
    // iceoryx2 removes the service as corrupted.
    if is_root() {
        assert!(!segment.exists(), "{} is left", segment.display());
        assert!(
            text.contains("1 unfinished shared-memory segment(s)"),
            "{text}"
        );
    }
}
