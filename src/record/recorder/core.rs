//! The recorder's core: frames in, JSON messages and acknowledgements out — gap counting per
//! channel, the events a log reader wants (state changes, operator requests), the
//! acknowledgement the controller paces itself by. No iceoryx2, no file, no clock: instants
//! come in as arguments, so a test drives it frame by frame.
//!
//! Nothing here runs on a real-time path: the recorder is an ordinary process.

use serde::Serialize;

use crate::record::channels::{
    CYCLE, CycleMsg, EVENTS, EventMsg, PARAMS, PLANT, ParamsMsg, PlantMsg, STATUS, StatusMsg,
    TELEMETRY, TelemetryMsg, state_text,
};
use crate::wire::{
    ControlNote, ControlRequest, ControllerState, FaultCode, JournalFrame, LAYOUT_VERSION,
    NO_JOURNAL, ParamLog, PlantFrame, RecorderAck, RecorderState, StatusFrame, TelemetryFrame,
};

/// A control request's name in events (`stop`, `re-arm`).
fn request_name(request: u32) -> &'static str {
    match ControlRequest::from_u32(request) {
        Some(ControlRequest::Rearm) => "re-arm",
        Some(ControlRequest::Stop) => "stop",
        None => "unknown request",
    }
}

/// Per-channel counts of one recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ChannelCounts {
    /// Frames received.
    pub received: u64,
    /// `seq` values missing between received frames (frames lost before the recorder).
    pub gaps: u64,
    /// Frames that came with a `seq` at or below the last one (a restarted publisher).
    pub restarts: u64,
}

/// `seq` bookkeeping of one stream.
#[derive(Clone, Copy, Debug, Default)]
struct SeqTrack {
    last: Option<u64>,
    counts: ChannelCounts,
}

impl SeqTrack {
    fn see(&mut self, seq: u64) {
        self.counts.received += 1;
        match self.last {
            Some(l) if seq > l => self.counts.gaps += seq - l - 1,
            Some(_) => self.counts.restarts += 1,
            None => {}
        }
        self.last = Some(seq);
    }
}

/// One message for the file: channel index (into
/// [`CHANNELS`](crate::record::channels::CHANNELS)), the frame's own instant
/// (`CLOCK_MONOTONIC` \[ns\]) and the JSON bytes.
#[derive(Clone, Debug, PartialEq)]
pub struct Out {
    /// Channel index.
    pub channel: usize,
    /// The frame's instant, `CLOCK_MONOTONIC` \[ns\] (the shell turns it into Unix time).
    pub t_ns: u64,
    /// JSON text.
    pub data: Vec<u8>,
}

/// The recorder's logic.
pub struct RecorderCore {
    journal: SeqTrack,
    telemetry: SeqTrack,
    plant: SeqTrack,
    status: SeqTrack,
    state: Option<u32>,
    finished: bool,
    failed: bool,
    queue_frames: u64,
    ack_seq: u64,
    events: u64,
    params: u64,
}

fn json<T: Serialize>(v: &T) -> Vec<u8> {
    // The channel messages are plain structs of numbers, strings and vectors: they always
    // serialize.
    serde_json::to_vec(v).unwrap_or_default()
}

impl RecorderCore {
    /// A core for queues of `queue_frames`.
    pub fn new(queue_frames: u64) -> Self {
        Self {
            journal: SeqTrack::default(),
            telemetry: SeqTrack::default(),
            plant: SeqTrack::default(),
            status: SeqTrack::default(),
            state: None,
            finished: false,
            failed: false,
            queue_frames,
            ack_seq: 0,
            events: 0,
            params: 0,
        }
    }

    fn event(
        &mut self,
        t_ns: u64,
        kind: &str,
        message: String,
        state: Option<u32>,
        fault: Option<u32>,
    ) -> Out {
        self.events += 1;
        let name = |v: u32| ControllerState::from_u32(v).map(|s| state_text(s).to_owned());
        Out {
            channel: EVENTS,
            t_ns,
            data: json(&EventMsg {
                t_ns,
                kind: kind.to_owned(),
                message,
                state_name: state.and_then(name),
                fault_name: fault
                    .and_then(FaultCode::from_u32)
                    .map(|f| f.name().to_owned()),
            }),
        }
    }

    /// A recorder note at `t_ns` (start, a gap, a write failure, the end).
    pub fn note(&mut self, t_ns: u64, message: String) -> Out {
        self.event(t_ns, "recorder", message, None, None)
    }

    /// A journal frame: its `/ehactl/cycle` message, then an event per operator request and
    /// per state change its answer shows, and a note for a gap before it.
    pub fn on_journal(&mut self, j: &JournalFrame, out: &mut Vec<Out>) {
        let before = self.journal.counts.gaps;
        let last = self.journal.last;
        self.journal.see(j.seq);
        let t = j.t_taken_ns;
        if self.journal.counts.gaps > before {
            let missing = self.journal.counts.gaps - before;
            let m = format!(
                "{missing} journal frame(s) lost before seq {} (after {}): the recorder fell behind",
                j.seq,
                last.unwrap_or(0)
            );
            out.push(self.note(t, m));
        }
        out.push(Out {
            channel: CYCLE,
            t_ns: t,
            data: json(&CycleMsg::from(j)),
        });
        for r in j.requests() {
            let m = format!("operator {} (id {})", request_name(r.request), r.request_id);
            out.push(self.event(t, "request", m, None, None));
        }
        if j.has(crate::wire::JOURNAL_FRAME) {
            let s = j.command.controller_state;
            if self.state != Some(s) {
                let fault = (s != ControllerState::Running as u32).then_some(j.command.fault_code);
                let m = format!(
                    "controller {} at sample {}",
                    ControllerState::from_u32(s).map_or("in an unknown state", state_text),
                    j.command.sample_seq
                );
                out.push(self.event(t, "state", m, Some(s), fault.filter(|&f| f != 0)));
                self.state = Some(s);
            }
        }
        if j.has(crate::wire::JOURNAL_FINISHED) {
            self.finished = true;
        }
    }

    /// A control note (`{prefix}/control_log`), taken at `now_ns`: who sent a request, as a
    /// `request` event at its send instant (else `now_ns`); the journal's event for the
    /// request acted on carries the same id.
    pub fn on_control_note(&mut self, n: &ControlNote, now_ns: u64) -> Out {
        let t = if n.t_request_ns != 0 {
            n.t_request_ns
        } else {
            now_ns
        };
        let m = format!(
            "{} sent by {} (id {})",
            request_name(n.request),
            n.who(),
            n.request_id
        );
        self.event(t, "request", m, None, None)
    }

    /// A telemetry frame: its `/ehactl/telemetry` message.
    pub fn on_telemetry(&mut self, t: &TelemetryFrame) -> Out {
        self.telemetry.see(t.seq);
        Out {
            channel: TELEMETRY,
            t_ns: t.t_command_ns,
            data: json(&TelemetryMsg::from(t)),
        }
    }

    /// A plant truth frame: its `/ehactl/plant` message.
    pub fn on_plant(&mut self, p: &PlantFrame) -> Out {
        self.plant.see(p.seq);
        Out {
            channel: PLANT,
            t_ns: p.t_sample_ns,
            data: json(&PlantMsg::from(p)),
        }
    }

    /// A status frame, if it is a new one (the service keeps the last): its `/ehactl/status`
    /// message. Status is latest-value: a skipped `seq` is not a loss.
    pub fn on_status(&mut self, s: &StatusFrame) -> Option<Out> {
        if self.status.last == Some(s.seq) {
            return None;
        }
        self.status.counts.received += 1;
        self.status.last = Some(s.seq);
        Some(Out {
            channel: STATUS,
            t_ns: s.t_status_ns,
            data: json(&StatusMsg::from(s)),
        })
    }

    /// A parameter change record (`{prefix}/param_log`), taken at `now_ns`: its
    /// `/ehactl/params` message, at the instant of the first frame computed with it (else the
    /// request's, else `now_ns`). A record whose text cannot be read becomes a recorder note.
    pub fn on_params(&mut self, p: &ParamLog, now_ns: u64) -> Out {
        let t = [p.t_first_ns, p.t_request_ns, now_ns]
            .into_iter()
            .find(|&t| t != 0)
            .unwrap_or(now_ns);
        match ParamsMsg::from_log(p) {
            Ok(m) => {
                self.params += 1;
                Out {
                    channel: PARAMS,
                    t_ns: t,
                    data: json(&m),
                }
            }
            Err(e) => self.note(t, format!("unreadable parameter change record: {e}")),
        }
    }

    /// Parameter change records written so far.
    pub fn params(&self) -> u64 {
        self.params
    }

    /// The file cannot be written any more: acknowledgements say so from now on.
    pub fn set_failed(&mut self) {
        self.failed = true;
    }

    /// Whether writing has failed.
    pub fn failed(&self) -> bool {
        self.failed
    }

    /// Whether the controller's last journal frame has come.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// The acknowledgement to publish now (`t_ns`): the newest journal `seq` taken.
    pub fn ack(&mut self, t_ns: u64) -> RecorderAck {
        self.ack_seq += 1;
        RecorderAck {
            layout_version: LAYOUT_VERSION,
            state: if self.failed {
                RecorderState::Failed
            } else {
                RecorderState::Recording
            } as u32,
            seq: self.journal.last.unwrap_or(NO_JOURNAL),
            queue_frames: self.queue_frames,
            gaps: self.journal.counts.gaps,
            ack_seq: self.ack_seq,
            t_ack_ns: t_ns,
        }
    }

    /// The counts so far: journal, telemetry, plant, status.
    pub fn counts(&self) -> [ChannelCounts; 4] {
        [
            self.journal.counts,
            self.telemetry.counts,
            self.plant.counts,
            self.status.counts,
        ]
    }

    /// Events written so far.
    pub fn events(&self) -> u64 {
        self.events
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{JOURNAL_FINISHED, JOURNAL_FRAME};

    fn frame(seq: u64, state: ControllerState) -> JournalFrame {
        let mut j = JournalFrame::zeroed();
        j.events = JOURNAL_FRAME;
        j.seq = seq;
        j.command.controller_state = state as u32;
        j.command.sample_seq = seq;
        j
    }

    #[test]
    fn gaps_state_changes_and_the_end_are_seen() {
        let mut c = RecorderCore::new(8);
        let mut out = Vec::new();
        c.on_journal(&frame(0, ControllerState::Armed), &mut out);
        c.on_journal(&frame(1, ControllerState::Running), &mut out);
        c.on_journal(&frame(4, ControllerState::Running), &mut out);
        let mut last = frame(5, ControllerState::SafeHold);
        last.command.fault_code = FaultCode::SensorStale as u32;
        last.events |= JOURNAL_FINISHED;
        c.on_journal(&last, &mut out);
        assert_eq!(c.counts()[0].gaps, 2);
        assert_eq!(out.iter().filter(|o| o.channel == CYCLE).count(), 4);
        let events: Vec<String> = out
            .iter()
            .filter(|o| o.channel == EVENTS)
            .map(|o| String::from_utf8(o.data.clone()).unwrap())
            .collect();
        assert_eq!(events.len(), 4, "{events:?}");
        assert!(events[2].contains("2 journal frame(s) lost before seq 4"));
        assert!(events[3].contains("sensor_stale"), "{}", events[3]);
        assert!(c.finished());
        let a = c.ack(9);
        assert_eq!((a.seq, a.gaps, a.queue_frames, a.ack_seq), (5, 2, 8, 1));
        c.set_failed();
        assert_eq!(c.ack(10).state, RecorderState::Failed as u32);
    }

    /// A control note becomes a `request` event naming who sent it, at its send instant, with
    /// the id the journal's event for the request acted on carries.
    #[test]
    fn a_control_note_is_a_request_event_naming_who_sent_it() {
        let mut c = RecorderCore::new(8);
        let f = crate::wire::ControlFrame {
            layout_version: LAYOUT_VERSION,
            request: ControlRequest::Stop as u32,
            request_id: 42,
            t_request_ns: 700,
        };
        let o = c.on_control_note(&ControlNote::new(&f, "zenoh:operator ana@desk pid 9"), 999);
        assert_eq!((o.channel, o.t_ns, c.events()), (EVENTS, 700, 1));
        let m: serde_json::Value = serde_json::from_slice(&o.data).unwrap();
        assert_eq!(m["kind"], "request");
        assert_eq!(
            m["message"],
            "stop sent by zenoh:operator ana@desk pid 9 (id 42)"
        );
        let mut j = frame(0, ControllerState::SafeHold);
        j.requests[0] = f;
        j.request_count = 1;
        let mut out = Vec::new();
        c.on_journal(&j, &mut out);
        let acted: Vec<String> = out
            .iter()
            .filter(|o| o.channel == EVENTS)
            .map(|o| String::from_utf8(o.data.clone()).unwrap())
            .collect();
        assert!(acted[0].contains("operator stop (id 42)"), "{acted:?}");
    }

    #[test]
    fn a_parameter_change_record_is_written_at_its_first_frame() {
        let mut c = RecorderCore::new(8);
        let text = r#"{"version":1,"first_seq":40,"changes":[{"key":"controller.k_per_s","axis":null,"old":"10.0","new":"15"}]}"#;
        let mut p = ParamLog::new(crate::wire::ParamSource::Request, 1, "me", text);
        p.first_seq = 40;
        p.t_request_ns = 100;
        p.t_first_ns = 250;
        let o = c.on_params(&p, 999);
        assert_eq!((o.channel, o.t_ns, c.params()), (PARAMS, 250, 1));
        let m: ParamsMsg = serde_json::from_slice(&o.data).unwrap();
        assert_eq!(
            (m.version, m.first_seq, m.changes[0].new.as_str()),
            (1, Some(40), "15")
        );
        let bad = ParamLog::new(crate::wire::ParamSource::Request, 2, "me", "{");
        let o = c.on_params(&bad, 999);
        assert_eq!((o.channel, o.t_ns, c.params()), (EVENTS, 999, 1));
    }

    #[test]
    fn a_status_frame_is_written_once() {
        let mut c = RecorderCore::new(8);
        let s = StatusFrame::zeroed();
        assert!(c.on_status(&s).is_some());
        assert!(c.on_status(&s).is_none());
        assert_eq!(RecorderCore::new(1).ack(0).seq, NO_JOURNAL);
    }
}
