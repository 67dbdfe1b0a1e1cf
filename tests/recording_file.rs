//! The MCAP files of a recording, on real files in a scratch directory: round trip, splits by
//! size and by duration, crash safety (files cut at many offsets, a writer SIGKILLed in a
//! child process, a writer whose file hits a size limit), repair, and the Python `mcap`
//! package (`tests/forge/read_mcap.py`) as a second, independent reader. Behaviour only, no
//! timing asserted.

mod common;

use std::io::{BufRead, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::record::file::{
    ChannelDef, Compression, Message, OpenError, RUN_METADATA, Recording, RecordingWriter, RunMeta,
    SUMMARY_METADATA, Split, WriteError, WriterOptions, file_name, read_dir, read_file, read_files,
};
use ehactl::record::repair::{REPAIR_METADATA, RepairError, repair};
use serde_json::Value;

/// Env var that turns the `child_writer` test into a child process's writer.
const CHILD: &str = "EHACTL_RECORDING_FILE_CHILD";
/// Env var naming the child's directory.
const CHILD_DIR: &str = "EHACTL_RECORDING_FILE_DIR";

fn channels() -> Vec<ChannelDef> {
    ["cycle", "telemetry", "status"]
        .iter()
        .map(|n| ChannelDef {
            topic: format!("/ehactl/{n}"),
            schema_name: format!("ehactl.{n}"),
            schema: format!(r#"{{"type":"object","title":"{n}"}}"#),
        })
        .collect()
}

fn meta() -> RunMeta {
    RunMeta {
        config_toml: "[run]\nname = \"recording_file\"\n".into(),
        machine_json: r#"{"cpus":2,"kernel":"test"}"#.into(),
        extra: vec![("ehactl.version".into(), "0.1.0".into())],
    }
}

/// Log time of message `i` with a step of `step_ns` \[ns\].
fn log_time(i: u64, step_ns: u64) -> u64 {
    1_765_000_000_000_000_000 + i * step_ns
}

/// A JSON message (`pad` extra characters), channel `i % 3`.
fn payload(i: u64, pad: usize) -> Vec<u8> {
    let y = (i as f64 * 1e-3).sin() * 0.0125;
    let s = format!(
        r#"{{"i":{i},"t_cycle_ns":{},"y_m":{y},"p_l_pa":{},"note":"{}"}}"#,
        i * 1000,
        (i as f64).sqrt() * 1e5,
        "x".repeat(pad)
    );
    s.into_bytes()
}

/// Write message `i` to `w`.
fn put(w: &mut RecordingWriter, i: u64, step_ns: u64, pad: usize) -> Result<(), WriteError> {
    let t = log_time(i, step_ns);
    w.write((i % 3) as usize, t, t - 7, &payload(i, pad))
}

/// Topic and schema name of channel `k`.
fn channel_names(k: usize) -> (&'static str, &'static str) {
    [
        ("/ehactl/cycle", "ehactl.cycle"),
        ("/ehactl/telemetry", "ehactl.telemetry"),
        ("/ehactl/status", "ehactl.status"),
    ][k]
}

/// Assert message `i` of `m` is as written.
fn assert_message(m: &Message, i: u64, step_ns: u64, pad: usize) {
    let t = log_time(i, step_ns);
    let (topic, schema) = channel_names((i % 3) as usize);
    assert_eq!(&*m.topic, topic, "message {i}");
    assert_eq!(&*m.schema_name, schema, "message {i}");
    assert_eq!(m.sequence, (i / 3) as u32, "message {i}");
    assert_eq!(
        (m.log_time_ns, m.publish_time_ns),
        (t, t - 7),
        "message {i}"
    );
    assert!(m.data == payload(i, pad), "message {i}: data");
}

/// Assert the messages of `rec` are messages `0..n` as written.
fn assert_prefix(rec: &Recording, n: u64, step_ns: u64, pad: usize) {
    assert_eq!(rec.messages.len() as u64, n, "{:?}", rec.truncated);
    for (i, m) in rec.messages.iter().enumerate() {
        assert_message(m, i as u64, step_ns, pad);
    }
}

/// Assert `rec`'s messages are the first ones of `all` (checked once with [`assert_prefix`]).
fn assert_prefix_of(rec: &Recording, all: &Recording) {
    assert!(rec.messages.len() <= all.messages.len());
    assert!(rec.messages[..] == all.messages[..rec.messages.len()]);
}

/// The Python reader on `files`: one JSON object per file.
fn python(files: &[PathBuf], messages: bool) -> Vec<Value> {
    let script = common::root().join("tests/forge/read_mcap.py");
    let mut c = Command::new("python3");
    c.arg(script);
    if !messages {
        c.arg("--counts");
    }
    c.args(files);
    let o = c.output().expect("python3 runs");
    assert!(
        o.status.success(),
        "read_mcap.py (needs `python3 -m pip install mcap==1.6.0`): {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Assert the Python reader's view of one file equals `rec` (the Rust reader's).
fn assert_python_agrees(py: &Value, rec: &Recording) {
    let mut counts = serde_json::Map::new();
    for m in &rec.messages {
        let n = counts
            .entry(m.topic.to_string())
            .or_insert(Value::from(0u64));
        *n = Value::from(n.as_u64().unwrap() + 1);
    }
    assert_eq!(py["counts"], Value::Object(counts), "{py:#}");
    assert_eq!(py["footer"].as_bool(), Some(rec.truncated.is_none()));
    assert_eq!(
        py["error"].is_null(),
        rec.truncated.is_none(),
        "{}",
        py["error"]
    );
    if let Some(ms) = py.get("messages") {
        let ms = ms.as_array().unwrap();
        assert_eq!(ms.len(), rec.messages.len());
        for (p, m) in ms.iter().zip(&rec.messages) {
            assert_eq!(p["topic"].as_str(), Some(&*m.topic));
            assert_eq!(p["schema"].as_str(), Some(&*m.schema_name));
            assert_eq!(p["sequence"].as_u64(), Some(u64::from(m.sequence)));
            assert_eq!(p["log_time"].as_u64(), Some(m.log_time_ns));
            assert_eq!(p["publish_time"].as_u64(), Some(m.publish_time_ns));
            let mine: Value = serde_json::from_slice(&m.data).unwrap();
            assert_eq!(p["data"], mine);
        }
    }
}

fn summary() -> Vec<(String, String)> {
    vec![("gaps".into(), "0".into()), ("dropped".into(), "0".into())]
}

#[test]
fn file_names_sort_by_start_in_utc() {
    // 2026-12-17T23:26:13.042Z, a leap day and the epoch.
    assert_eq!(
        file_name("run", 1_797_549_973_042_999_999, 3),
        "run-20261217T232613.042Z-0003.mcap"
    );
    assert_eq!(
        file_name("r", 951_782_400_000_000_000, 0),
        "r-20000229T000000.000Z-0000.mcap"
    );
    assert_eq!(file_name("r", 0, 12), "r-19700101T000000.000Z-0012.mcap");
    assert_eq!(
        file_name("r", 4_107_542_399_999_000_000, 0),
        "r-21000228T235959.999Z-0000.mcap"
    );
    assert_eq!(
        file_name("r", 4_107_542_400_000_000_000, 0),
        "r-21000301T000000.000Z-0000.mcap"
    );
}

#[test]
fn three_channels_and_100k_messages_come_back_bit_for_bit() {
    let dir = common::scratch("recording_file_round_trip");
    let n = 100_000;
    let (step, pad) = (1_000, 20);
    let mut w = RecordingWriter::create(&dir, "rt", &channels(), &meta(), WriterOptions::default())
        .unwrap();
    for i in 0..n {
        put(&mut w, i, step, pad).unwrap();
    }
    assert_eq!(w.counts(), [33_334, 33_333, 33_333]);
    let report = w.finish(&summary()).unwrap();
    assert_eq!(report.files.len(), 1);
    assert_eq!(report.files[0].messages, n);
    assert_eq!(
        report.messages,
        channels()
            .iter()
            .zip([33_334, 33_333, 33_333])
            .map(|(c, k)| (c.topic.clone(), k))
            .collect::<Vec<_>>()
    );
    let path = &report.files[0].path;
    assert_eq!(std::fs::metadata(path).unwrap().len(), report.bytes);
    eprintln!(
        "{n} messages of ~{} B: {} B, {:.1} B/message, {} chunks",
        payload(n / 2, pad).len(),
        report.bytes,
        report.bytes as f64 / n as f64,
        report.files[0].chunks
    );

    let rec = read_file(path).unwrap();
    assert_eq!(rec.truncated, None);
    assert_prefix(&rec, n, step, pad);
    assert_eq!(rec.chunks, report.files[0].chunks);
    let run = rec.metadata_named(RUN_METADATA).unwrap();
    assert_eq!(run.entries["config.toml"], meta().config_toml);
    assert_eq!(run.entries["machine.json"], meta().machine_json);
    assert_eq!(run.entries["ehactl.version"], "0.1.0");
    let last = rec.metadata.last().unwrap();
    assert_eq!(last.name, SUMMARY_METADATA);
    assert_eq!(last.entries["gaps"], "0");
    let att: Vec<(&str, &[u8])> = rec
        .attachments
        .iter()
        .map(|a| (a.name.as_str(), a.data.as_slice()))
        .collect();
    assert_eq!(
        att,
        [
            ("config.toml", meta().config_toml.as_bytes()),
            ("machine.json", meta().machine_json.as_bytes())
        ]
    );
    assert_eq!(rec.channels.len(), 3);
    assert_eq!(rec.channels[0].schema_encoding, "jsonschema");
    assert_eq!(rec.channels[0].message_encoding, "json");
    assert_eq!(rec.channels[0].schema, channels()[0].schema.as_bytes());

    let py = python(std::slice::from_ref(path), true);
    assert_python_agrees(&py[0], &rec);
    let names: Vec<&str> = py[0]["metadata"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, [RUN_METADATA, SUMMARY_METADATA]);
    assert_eq!(
        py[0]["attachments"],
        serde_json::json!(["config.toml", "machine.json"])
    );
}

/// Every file of a split recording opens alone and is whole; the names sort by start; the
/// files together hold the messages in order.
fn assert_split(dir: &Path, report_files: &[PathBuf], n: u64, step: u64, pad: usize) {
    let mut sorted = report_files.to_vec();
    sorted.sort();
    assert_eq!(sorted, report_files, "names sort in writing order");
    let mut starts = Vec::new();
    for (k, p) in report_files.iter().enumerate() {
        let name = p.file_name().unwrap().to_str().unwrap();
        assert!(name.ends_with(&format!("-{k:04}.mcap")), "{name}");
        let rec = read_file(p).unwrap();
        assert_eq!(rec.truncated, None, "{name}");
        assert_eq!(rec.channels.len(), 3, "{name}: self-contained");
        assert!(rec.metadata_named(RUN_METADATA).is_some(), "{name}");
        assert_eq!(rec.attachments.len(), if k == 0 { 2 } else { 0 }, "{name}");
        assert_eq!(
            rec.metadata_named(SUMMARY_METADATA).is_some(),
            k + 1 == report_files.len(),
            "{name}"
        );
        assert!(!rec.messages.is_empty(), "{name}");
        starts.push(rec.messages[0].log_time_ns);
    }
    assert!(starts.windows(2).all(|w| w[0] < w[1]), "{starts:?}");
    let all = read_dir(dir).unwrap();
    assert_eq!(all.truncated, None);
    assert_eq!(all.files, report_files);
    assert_prefix(&all, n, step, pad);
    assert_eq!(read_files(report_files).unwrap(), all);
    let py = python(report_files, false);
    let total: u64 = py
        .iter()
        .flat_map(|f| {
            assert!(f["error"].is_null(), "{f}");
            f["counts"]
                .as_object()
                .unwrap()
                .values()
                .map(|v| v.as_u64().unwrap())
        })
        .sum();
    assert_eq!(total, n);
}

#[test]
fn a_recording_splits_by_size_into_files_that_open_alone() {
    let dir = common::scratch("recording_file_split_size");
    let (n, step, pad) = (20_000, 1_000, 40);
    let max = 64 << 10;
    let opts = WriterOptions {
        split: Split {
            max_duration_ns: None,
            max_bytes: Some(max),
        },
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let mut w = RecordingWriter::create(&dir, "size", &channels(), &meta(), opts).unwrap();
    for i in 0..n {
        put(&mut w, i, step, pad).unwrap();
    }
    let report = w.finish(&summary()).unwrap();
    assert!(report.files.len() >= 10, "{} files", report.files.len());
    for f in &report.files {
        // At most one chunk (max / 8) and the summary past the limit.
        assert!(f.bytes <= max + max / 8 + 8192, "{f:?}");
    }
    let paths: Vec<PathBuf> = report.files.iter().map(|f| f.path.clone()).collect();
    assert_split(&dir, &paths, n, step, pad);
}

#[test]
fn a_recording_splits_by_duration_into_files_that_open_alone() {
    let dir = common::scratch("recording_file_split_duration");
    let (n, step, pad) = (1_000, 10_000_000, 10);
    let max = 2_000_000_000;
    let opts = WriterOptions {
        split: Split {
            max_duration_ns: Some(max),
            max_bytes: None,
        },
        ..WriterOptions::default()
    };
    let mut w = RecordingWriter::create(&dir, "dur", &channels(), &meta(), opts).unwrap();
    for i in 0..n {
        put(&mut w, i, step, pad).unwrap();
    }
    let report = w.finish(&summary()).unwrap();
    // 10 s of log time in files of 2 s.
    assert_eq!(report.files.len(), 5);
    for f in &report.files {
        let rec = read_file(&f.path).unwrap();
        let span = rec.messages.last().unwrap().log_time_ns - rec.messages[0].log_time_ns;
        assert!(span < max, "{span}");
        assert_eq!(rec.messages.len(), 200);
    }
    let paths: Vec<PathBuf> = report.files.iter().map(|f| f.path.clone()).collect();
    assert_split(&dir, &paths, n, step, pad);
}

#[test]
fn chunks_close_by_log_time_and_by_tick() {
    let dir = common::scratch("recording_file_chunk_close");
    let opts = WriterOptions::default(); // 500 ms
    let mut w = RecordingWriter::create(&dir, "close", &channels(), &meta(), opts).unwrap();
    // 50 messages 100 ms apart: the log time closes a chunk every 5 messages (the wall clock
    // may close more, never fewer).
    for i in 0..50 {
        put(&mut w, i, 100_000_000, 0).unwrap();
    }
    let path = w.current_path().unwrap().to_owned();
    // Nine chunks of messages are closed and readable while the writer is open.
    let live = read_file(&path).unwrap();
    assert!(live.truncated.is_some());
    assert!(live.messages.len() >= 45, "{}", live.messages.len());
    assert_prefix(&live, live.messages.len() as u64, 100_000_000, 0);
    // The wall-clock case: no message comes, the tick closes the last chunk.
    assert!(w.tick(Instant::now() + Duration::from_secs(1)).unwrap());
    assert!(!w.tick(Instant::now() + Duration::from_secs(2)).unwrap());
    let live = read_file(&path).unwrap();
    assert_prefix(&live, 50, 100_000_000, 0);
    let chunks = live.chunks;
    // The schemas' chunk and at least ten of messages.
    assert!((11..=51).contains(&chunks), "{chunks}");
    let report = w.finish(&[]).unwrap();
    assert_eq!(report.files[0].chunks, chunks);
    let rec = read_file(&path).unwrap();
    assert_eq!(rec.truncated, None);
    assert_eq!(rec.chunks, chunks);
}

#[test]
fn a_dropped_writer_still_ends_its_file() {
    let dir = common::scratch("recording_file_dropped");
    let mut w =
        RecordingWriter::create(&dir, "drop", &channels(), &meta(), WriterOptions::default())
            .unwrap();
    for i in 0..30 {
        put(&mut w, i, 1_000, 5).unwrap();
    }
    let path = w.current_path().unwrap().to_owned();
    drop(w);
    let rec = read_file(&path).unwrap();
    assert_eq!(rec.truncated, None);
    assert_prefix(&rec, 30, 1_000, 5);
    assert!(rec.metadata_named(SUMMARY_METADATA).is_none());
}

#[test]
fn bad_options_are_open_errors() {
    let dir = common::scratch("recording_file_bad_options");
    let bad = |opts: WriterOptions, ch: &[ChannelDef], stem: &str| {
        RecordingWriter::create(&dir, stem, ch, &meta(), opts)
            .err()
            .unwrap()
    };
    let close = |ns| WriterOptions {
        chunk_close_ns: ns,
        ..WriterOptions::default()
    };
    assert!(matches!(
        bad(close(0), &channels(), "s"),
        OpenError::ChunkClose(0)
    ));
    assert!(matches!(
        bad(close(1_000_000_001), &channels(), "s"),
        OpenError::ChunkClose(_)
    ));
    assert!(matches!(bad(close(1), &[], "s"), OpenError::Channels(_)));
    let twice = [channels()[0].clone(), channels()[0].clone()];
    assert!(matches!(bad(close(1), &twice, "s"), OpenError::Channels(_)));
    assert!(matches!(
        bad(close(1), &channels(), "a/b"),
        OpenError::Stem(_)
    ));
    assert!(matches!(bad(close(1), &channels(), ""), OpenError::Stem(_)));
    // A writer refuses a channel it does not have, and keeps working.
    let mut w = RecordingWriter::create(&dir, "ok", &channels(), &meta(), close(1)).unwrap();
    assert!(matches!(
        w.write(3, 1, 1, b"{}"),
        Err(WriteError::Channel { index: 3, count: 3 })
    ));
    assert!(w.failed().is_none());
    w.write(0, 1, 1, b"{}").unwrap();
    assert_eq!(w.finish(&[]).unwrap().messages[0].1, 1);
}

#[test]
fn a_file_cut_at_any_offset_gives_every_closed_chunk() {
    let dir = common::scratch("recording_file_cut");
    let (step, pad) = (1_000, 30);
    let mut w =
        RecordingWriter::create(&dir, "cut", &channels(), &meta(), WriterOptions::default())
            .unwrap();
    let path = w.current_path().unwrap().to_owned();
    // (file size after a chunk close, messages in the file then)
    let mut closed = vec![(std::fs::metadata(&path).unwrap().len(), 0u64)];
    let mut i = 0;
    for _ in 0..8 {
        for _ in 0..150 {
            put(&mut w, i, step, pad).unwrap();
            i += 1;
        }
        w.close_chunk().unwrap();
        closed.push((std::fs::metadata(&path).unwrap().len(), i));
    }
    let n = i;
    w.finish(&summary()).unwrap();
    let whole = std::fs::read(&path).unwrap();
    let all = read_file(&path).unwrap();
    assert_eq!(all.truncated, None);
    assert_prefix(&all, n, step, pad);
    let cut_path = dir.join("cut.mcap");
    let mut python_cuts = Vec::new();
    let len = whole.len() as u64;
    // Every byte of the file's start and of its summary, every byte around each chunk's end,
    // and a stride through the chunks.
    let mut cuts: Vec<u64> = (0..closed[0].0 + 16).collect();
    for &(size, _) in &closed {
        cuts.extend(size.saturating_sub(24)..(size + 24).min(len));
    }
    cuts.extend(closed.last().unwrap().0..len);
    cuts.extend((0..len).step_by(97));
    cuts.sort();
    cuts.dedup();
    for at in cuts {
        std::fs::write(&cut_path, &whole[..at as usize]).unwrap();
        let rec = match read_file(&cut_path) {
            Ok(r) => r,
            Err(e) => panic!("cut at {at}: {e}"),
        };
        assert!(rec.truncated.is_some(), "cut at {at}");
        // Every chunk closed before the cut is there; at most the one being cut is not.
        let k = closed
            .iter()
            .rposition(|&(size, _)| size <= at)
            .unwrap_or(0);
        let lo = if at >= closed[0].0 { closed[k].1 } else { 0 };
        let hi = closed.get(k + 1).map_or(n, |c| c.1);
        let got = rec.messages.len() as u64;
        assert!(
            lo <= got && got <= hi,
            "cut at {at}: {got} not in {lo}..={hi}"
        );
        assert_prefix_of(&rec, &all);
        if at >= closed.last().unwrap().0 {
            assert_eq!(got, n, "cut in the summary at {at}");
        }
        if python_cuts.len() < 40 && at % 211 < 2 {
            let p = dir.join(format!("cut-{at}.mcap"));
            std::fs::write(&p, &whole[..at as usize]).unwrap();
            python_cuts.push((p, rec));
        }
    }
    // The Python package reads the same messages up to the damage.
    let paths: Vec<PathBuf> = python_cuts.iter().map(|(p, _)| p.clone()).collect();
    for (py, (_, rec)) in python(&paths, true).iter().zip(&python_cuts) {
        if rec.damage_offset.is_some_and(|o| o < 8) {
            continue; // cut in the magic: Python reports it, nothing to compare
        }
        assert_python_agrees(py, rec);
    }

    // A file cut inside a chunk is repaired into a whole one both readers read completely.
    let mid = (closed[4].0 + closed[5].0) / 2;
    std::fs::write(&cut_path, &whole[..mid as usize]).unwrap();
    let fixed = dir.join("cut-repaired.mcap");
    let report = repair(&cut_path, &fixed).unwrap();
    assert!(report.damage.is_some());
    let off = report.damage_offset.unwrap();
    assert!(closed[4].0 <= off && off < mid, "{off}");
    assert_eq!(report.messages, closed[4].1);
    assert_eq!(report.chunks, 5); // the schemas' chunk and four of messages
    assert_eq!(report.bytes_in, mid);
    let rec = read_file(&fixed).unwrap();
    assert_eq!(rec.truncated, None);
    assert_prefix(&rec, closed[4].1, step, pad);
    assert!(rec.metadata_named(RUN_METADATA).is_some());
    let note = rec.metadata_named(REPAIR_METADATA).unwrap();
    assert_eq!(note.entries["messages"], closed[4].1.to_string());
    assert_eq!(note.entries["damage_offset"], off.to_string());
    assert_eq!(rec.attachments.len(), 2);
    assert_python_agrees(&python(std::slice::from_ref(&fixed), true)[0], &rec);
    // Repair never overwrites.
    assert!(matches!(
        repair(&cut_path, &fixed),
        Err(RepairError::Create { .. })
    ));
    assert!(matches!(
        repair(&cut_path, &cut_path),
        Err(RepairError::SamePath { .. })
    ));
}

/// The child side of the crash tests (a no-op unless [`CHILD`] is set).
#[test]
fn child_writer() {
    let Ok(mode) = std::env::var(CHILD) else {
        return;
    };
    let dir = PathBuf::from(std::env::var(CHILD_DIR).unwrap());
    let (step, pad) = (1_000, 30);
    let opts = WriterOptions {
        chunk_close_ns: 1_000_000_000,
        fsync: mode == "kill",
        ..WriterOptions::default()
    };
    let mut w = RecordingWriter::create(&dir, "child", &channels(), &meta(), opts).unwrap();
    let out = std::io::stdout();
    let say = |s: String| {
        let mut o = out.lock();
        // On a line of its own: libtest writes `test child_writer ... ` before it.
        writeln!(o, "\n@{s}").unwrap();
        o.flush().unwrap();
    };
    say(format!("path {}", w.current_path().unwrap().display()));
    match mode.as_str() {
        "kill" => {
            let mut i = 0;
            for _ in 0..5 {
                for _ in 0..300 {
                    put(&mut w, i, step, pad).unwrap();
                    i += 1;
                }
                w.close_chunk().unwrap();
                say(format!("closed {i}"));
            }
            for _ in 0..100 {
                put(&mut w, i, step, pad).unwrap();
                i += 1;
            }
            say(format!("open {i}"));
            loop {
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        "full" => {
            let mut i = 0;
            let mut last_closed = 0;
            let err = loop {
                let mut e = None;
                for _ in 0..100 {
                    if let Err(x) = put(&mut w, i, step, pad) {
                        e = Some(x);
                        break;
                    }
                    i += 1;
                }
                if let Some(e) = e {
                    break e;
                }
                if let Err(e) = w.close_chunk() {
                    break e;
                }
                last_closed = i;
                assert!(i < 1_000_000, "the size limit never hit");
            };
            let failed = w.failed().expect("failed after a write error").to_owned();
            say(format!("closed {last_closed}"));
            say(format!("error {err}"));
            say(format!("failed {}", failed.display()));
            say(format!(
                "size {}",
                std::fs::metadata(&failed).unwrap().len()
            ));
            // Every later call refuses at once; the caller goes on counting.
            let mut refused = 0;
            for k in 0..1000 {
                if matches!(
                    put(&mut w, i + k, step, pad),
                    Err(WriteError::Failed { .. })
                ) {
                    refused += 1;
                }
            }
            assert!(matches!(w.close_chunk(), Err(WriteError::Failed { .. })));
            assert!(matches!(
                w.tick(Instant::now()),
                Err(WriteError::Failed { .. })
            ));
            say(format!("refused {refused}"));
            assert!(matches!(w.finish(&[]), Err(WriteError::Failed { .. })));
            say("done".into());
        }
        m => panic!("unknown child mode {m}"),
    }
}

/// Start the child writer in `mode` (through `wrapper` if given), its stdout piped.
fn spawn_child(mode: &str, dir: &Path, wrapper: Option<&[&str]>) -> std::process::Child {
    let exe = std::env::current_exe().unwrap();
    let mut c = match wrapper {
        Some(w) => {
            let mut c = Command::new(w[0]);
            c.args(&w[1..]).arg(&exe);
            c
        }
        None => Command::new(&exe),
    };
    c.args(["--exact", "child_writer", "--nocapture", "--test-threads=1"])
        .env(CHILD, mode)
        .env(CHILD_DIR, dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// The value after `key ` on the child's lines, in order.
fn field<'a>(lines: &'a [String], key: &str) -> Vec<&'a str> {
    lines
        .iter()
        .filter_map(|l| {
            l.strip_prefix('@')
                .and_then(|r| r.strip_prefix(key))
                .and_then(|r| r.strip_prefix(' '))
        })
        .collect()
}

#[test]
fn a_sigkilled_writer_loses_at_most_the_open_chunk() {
    let dir = common::scratch("recording_file_sigkill");
    let mut child = spawn_child("kill", &dir, None);
    let mut lines = Vec::new();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    loop {
        let mut l = String::new();
        assert!(out.read_line(&mut l).unwrap() > 0, "child ended: {lines:?}");
        let done = l.starts_with("@open ");
        lines.push(l.trim_end().to_owned());
        if done {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success());
    let path = PathBuf::from(field(&lines, "path")[0]);
    let closed: u64 = field(&lines, "closed").last().unwrap().parse().unwrap();
    assert_eq!(closed, 1500);
    let (step, pad) = (1_000, 30);

    let rec = read_file(&path).unwrap();
    assert!(rec.truncated.is_some());
    assert_prefix(&rec, closed, step, pad);
    assert_eq!(rec.chunks, 6);
    assert_python_agrees(&python(std::slice::from_ref(&path), true)[0], &rec);

    let fixed = dir.join("repaired.mcap");
    let report = repair(&path, &fixed).unwrap();
    assert_eq!(report.messages, closed);
    assert_eq!(report.chunks, 6);
    assert_eq!(report.damage_offset, Some(report.bytes_in));
    let back = read_file(&fixed).unwrap();
    assert_eq!(back.truncated, None);
    assert_eq!(back.messages, rec.messages);
    let py = python(&[fixed], true);
    assert_python_agrees(&py[0], &back);
    assert!(py[0]["error"].is_null());
}

#[test]
fn a_full_disk_stops_the_writer_and_keeps_what_was_closed() {
    let dir = common::scratch("recording_file_full");
    // A file size limit stands for a full disk: past it, write() fails with EFBIG (SIGXFSZ
    // ignored, which the exec keeps).
    let limit = 150_000;
    let wrap = format!(
        "import os, resource, signal, sys\n\
         signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n\
         resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n\
         os.execv(sys.argv[1], sys.argv[1:])\n"
    );
    let child = spawn_child("full", &dir, Some(&["python3", "-c", &wrap]));
    let o = child.wait_with_output().unwrap();
    let lines: Vec<String> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    assert!(o.status.success(), "{lines:?}");
    assert!(lines.iter().any(|l| l == "@done"), "{lines:?}");
    let path = PathBuf::from(field(&lines, "path")[0]);
    assert_eq!(field(&lines, "failed"), [path.to_str().unwrap()]);
    let err = field(&lines, "error")[0];
    assert!(err.contains(path.to_str().unwrap()), "{err}");
    assert_eq!(field(&lines, "refused"), ["1000"]);
    let closed: u64 = field(&lines, "closed")[0].parse().unwrap();
    assert!(closed > 0);
    // Nothing reached the file after the failure, not even when the writer was dropped.
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size <= limit);
    assert_eq!(field(&lines, "size"), [size.to_string()]);

    let rec = read_file(&path).unwrap();
    assert!(rec.truncated.is_some());
    let got = rec.messages.len() as u64;
    // Every closed chunk; the chunk being written when the disk filled is cut.
    assert!(got >= closed && got <= closed + 100, "{got} vs {closed}");
    assert_prefix(&rec, got, 1_000, 30);
    assert_python_agrees(&python(&[path], true)[0], &rec);
}

#[test]
fn a_directory_gone_at_a_split_stops_the_writer_and_keeps_the_files() {
    let base = common::scratch("recording_file_dir_gone");
    let dir = base.join("rec");
    let (step, pad) = (1_000, 40);
    let opts = WriterOptions {
        split: Split {
            max_duration_ns: None,
            max_bytes: Some(16 << 10),
        },
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let mut w = RecordingWriter::create(&dir, "gone", &channels(), &meta(), opts).unwrap();
    let mut i = 0;
    while w.finished_files().len() < 2 {
        put(&mut w, i, step, pad).unwrap();
        i += 1;
    }
    // The directory moves away (works for root too, unlike a permission change): the open
    // file moves with it, the next file of the split cannot be created.
    let moved = base.join("moved");
    std::fs::rename(&dir, &moved).unwrap();
    let err = loop {
        match put(&mut w, i, step, pad) {
            Ok(()) => i += 1,
            Err(e) => break e,
        }
        assert!(i < 100_000, "no split");
    };
    let WriteError::Split { path, .. } = &err else {
        panic!("{err:?}")
    };
    assert!(path.starts_with(&dir), "{err}");
    assert!(err.to_string().contains(path.to_str().unwrap()), "{err}");
    assert_eq!(w.failed(), Some(path.as_path()));
    assert!(matches!(
        put(&mut w, i, step, pad),
        Err(WriteError::Failed { .. })
    ));
    // Every message written before the error is in the files, which are whole.
    let rec = read_dir(&moved).unwrap();
    assert_eq!(rec.truncated, None);
    assert_eq!(rec.files.len(), 3);
    assert_prefix(&rec, i, step, pad);
}

#[test]
fn an_unwritable_directory_is_an_open_error_naming_it() {
    let base = common::scratch("recording_file_unwritable");
    let file = base.join("a-file");
    std::fs::write(&file, b"not a directory").unwrap();
    let dir = file.join("recordings");
    let e = RecordingWriter::create(&dir, "x", &channels(), &meta(), WriterOptions::default())
        .err()
        .unwrap();
    assert!(
        matches!(&e, OpenError::Dir { path, .. } if *path == dir),
        "{e:?}"
    );
    assert!(e.to_string().contains(dir.to_str().unwrap()), "{e}");

    // A directory without write permission (not a refusal for root, who is not tested).
    use std::os::unix::fs::PermissionsExt;
    let ro = base.join("read-only");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    let privileged = std::fs::write(ro.join("probe"), b"").is_ok();
    if !privileged {
        let e = RecordingWriter::create(&ro, "x", &channels(), &meta(), WriterOptions::default())
            .err()
            .unwrap();
        assert!(
            matches!(&e, OpenError::File { path, .. } if path.starts_with(&ro)),
            "{e:?}"
        );
        assert!(e.to_string().contains(ro.to_str().unwrap()), "{e}");
    }
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();

    // A stream with no space from its first byte.
    let full = Path::new("/dev/full");
    let f = std::fs::File::options().write(true).open(full).unwrap();
    let e = RecordingWriter::create_on(f, full, &channels(), &meta(), WriterOptions::default())
        .err()
        .unwrap();
    assert!(
        matches!(&e, OpenError::File { path, .. } if path == full),
        "{e:?}"
    );
    assert!(e.to_string().contains("/dev/full"), "{e}");
}

/// Not a test of behaviour: the write rate of 400-byte JSON messages (run with
/// `--ignored --nocapture`).
#[test]
#[ignore]
fn throughput_of_400_byte_messages() {
    let dir = common::scratch("recording_file_throughput");
    let n = 200_000;
    // A cycle-like frame: times and f64 fields that change every message, padded to 400 B.
    let data: Vec<Vec<u8>> = (0..4096u64)
        .map(|i| {
            let x = i as f64;
            let mut s = format!(
                r#"{{"t_sample_ns":{},"t_send_ns":{}"#,
                1_000_000 * i,
                1_000_000 * i + 41_377
            );
            for k in 0..11 {
                let v = ((x + 1.0) * (k as f64 + 0.37)).sin() * 10f64.powi(k % 6 - 2);
                s.push_str(&format!(r#","f{k}":{v}"#));
            }
            s.push_str(r#","note":""#);
            while s.len() < 398 {
                s.push('x');
            }
            s.push_str(r#""}"#);
            assert_eq!(s.len(), 400);
            serde_json::from_str::<Value>(&s).unwrap();
            s.into_bytes()
        })
        .collect();
    for (name, fsync) in [("no fsync", false), ("fsync per chunk", true)] {
        let opts = WriterOptions {
            fsync,
            ..WriterOptions::default()
        };
        let mut w = RecordingWriter::create(&dir, "tp", &channels(), &meta(), opts).unwrap();
        let t0 = Instant::now();
        for i in 0..n {
            let t = log_time(i, 1_000);
            w.write((i % 3) as usize, t, t, &data[(i % 4096) as usize])
                .unwrap();
        }
        let r = w.finish(&[]).unwrap();
        let s = t0.elapsed().as_secs_f64();
        eprintln!(
            "{name}: {n} messages of {} B in {s:.3} s: {:.0} messages/s, {:.1} B/message on disk",
            data[0].len(),
            n as f64 / s,
            r.bytes as f64 / n as f64
        );
    }
}
