//! The wire types exchanged over iceoryx2: one sensor frame per sample from the
//! plant or bridge, one command frame per cycle from the controller, one telemetry frame per
//! cycle for recorders, the controller's status frames for monitors, operator requests
//! (control frames) to the controller, and the live-parameter service's requests, responses
//! and change records ([`param`]).
//!
//! Every type is `#[repr(C)]`, made of fixed-width fields only, has **no implicit padding**
//! (checked at compile time below and by the layout test), and carries an explicit iceoryx2
//! type name. Every frame starts with `layout_version: u32` ([`LAYOUT_VERSION`]) and carries
//! `seq` (+1 per frame, per publisher and frame type: every command frame the controller
//! publishes, answers and announcements alike, takes the next command `seq`) and
//! `CLOCK_MONOTONIC` timestamps in nanoseconds. Frames hold [`MAX_AXES`] axis slots; only the
//! first `axis_count` are meaningful, the rest are zero (the controller zeroes them in every
//! command and telemetry frame, whatever an earlier frame carried).
//!
//! # The conversation
//!
//! * **Sensor → controller.** The I/O side (plant, bridge, a client) publishes one
//!   [`SensorFrame`] per sample, `seq` +1 per frame. The controller checks each frame it takes
//!   (the checks below) and answers it.
//! * **Controller → I/O side: answers.** Every sensor frame the controller *takes* gets exactly
//!   one [`CommandFrame`] with `sample_seq` = that frame's `seq`. In `Running` it carries the
//!   pipelines' command; for a refused frame in `Running`, the previous command again; in every
//!   other state the safe command (`controller.safe_command_v`) with the state and fault code.
//!   An I/O side waiting for its answer keys on `sample_seq`. (In timer and triggered modes the
//!   controller takes only the newest frame of each period: a frame overwritten before it was
//!   taken is never answered.)
//! * **Announcements.** Every state change that no answer carries — arming at start-up, SafeHold
//!   on stale input, an automatic or operator re-arm, an operator stop, an overrun trip, the
//!   lockstep input timeout — is published as a command frame with `sample_seq` = [`NO_SAMPLE`],
//!   `t_sample_ns` = 0, the safe command, and followed by a status frame, in every mode. An
//!   I/O side waiting for an answer must skip frames with `sample_seq` = [`NO_SAMPLE`]. The
//!   command service keeps one frame, so an announcement never goes out while an answer may be
//!   unread: in timer and triggered modes it goes out at the next cycle boundary (or at once on
//!   a stale cycle), in lockstep when the next sensor frame has arrived (before its answer) or
//!   on the input timeout. A reader with a one-frame buffer may therefore see an
//!   announcement's `seq` only as a gap.
//! * **The last frame.** When the controller ends it publishes one more command frame, state
//!   `Stopped`, `sample_seq` = [`NO_SAMPLE`], the safe command, its own `seq` (+1), and the
//!   last SafeHold reason as `fault_code` (0 if there was none) and its `fault_axis`.
//! * **Status.** A [`StatusFrame`] every `safety.status_every_cycles` cycles and on every
//!   state change; while no sensor frames come it still goes out every status period (timer
//!   and triggered: stale cycles are cycles; lockstep: every `status_every_cycles` sample
//!   periods of the wall clock), so `ehactl status` answers against an idle controller.
//!   `ehactl status` exits with status 1 when no status frame arrives within its timeout (3 s
//!   by default) or on an iceoryx2 failure.
//! * **Operator requests.** [`ControlFrame`]s, read at the cycle boundary (lockstep: at every
//!   poll, also while idle); see the `ControlFrame` section.
//! * **Live parameters.** A client sends a [`ParamRequest`] on `{prefix}/param`; the
//!   controller's parameter thread checks it off the real-time thread and answers with
//!   [`ParamResponse`]s. An accepted change is taken by the loop at a cycle boundary: the
//!   answer names the first sensor frame computed with it (`first_seq`), and from that frame on
//!   telemetry and status carry the new `param_version`; each change taken is published once
//!   as a [`ParamLog`] on `{prefix}/param_log` and marked in the journal (`JOURNAL_PARAMS`).
//! * **`sensor_ready`.** Only a controller in `triggered` mode waits on this event (at most
//!   1 ms, then it looks anyway); a timer-mode controller follows its own clock and a lockstep
//!   one polls the sensor service, so a lockstep or timer-mode peer need not notify it. A
//!   lockstep plant publishes sample k, then polls `{prefix}/command` until a frame with
//!   `sample_seq` = k arrives (or one with state `Stopped`, the controller's last), skipping
//!   announcements, and calls `update_connections` on its publisher while it waits so that a
//!   controller that attached late still receives sample k; only then does it publish k + 1
//!   (`tests/lockstep_peer.rs`).
//!
//! # Reserved bits and fields
//!
//! Writers set reserved status bits (4–31 of [`SensorAxis::status`]) and every `_reserved`
//! field to zero. Readers ignore them: a sensor frame with reserved bits or a non-zero
//! `_reserved` word is judged as if they were zero, so a newer driver that defines another bit
//! still talks to this controller. Only [`STATUS_SENSOR_FAULT`] refuses a frame and only
//! [`STATUS_END_OF_RUN`] ends a run; the bridge passes the driver's bits through and adds its
//! own [`STATUS_SAFE_COMMAND_LATCHED`].
//!
//! # What the controller accepts
//!
//! A sensor frame is refused (counted per class in [`StatusFrame::rejections`], and never
//! reaching the command) when its `layout_version` or `axis_count` is wrong; an active axis
//! holds a NaN or infinity, a value outside `safety.y_min_m..=y_max_m`, `|P_L|` >
//! `safety.p_l_max_pa` or `|v_e|` > `safety.v_e_max_v`, or has [`STATUS_SENSOR_FAULT`] set;
//! its `seq` equals the last accepted one (duplicate), is below it (out of order) or more than
//! `safety.max_seq_jump` ahead (jump); its `t_sample_ns` is *earlier* than the last accepted
//! frame's (an equal time stamp, as from a driver with a coarse clock, is accepted); or its
//! values repeat bit for bit for `safety.frozen_after_frames` frames (frozen). After a re-arm
//! the sequence checks start afresh (a restarted I/O side may count from 0 again).
//!
//! Trips into SafeHold (the fault codes, [`FaultCode`]): `safety.trip_after` refusals in a row
//! (sensor invalid); `safety.stale_after_cycles` cycles without a new frame while Running
//! (sensor stale; timer and triggered modes), or in lockstep `realtime.lockstep_timeout_s`
//! without a frame (sensor stale; the controller then ends, see below); a measured position
//! or `|P_L|` outside `safety.limits`; a command outside `±u_abs_max_v` or not finite; an
//! observer refusing its sample; `safety.overrun_trip_after` overruns in a row; an operator
//! stop. SafeHold is latched until `ehactl rearm` or `safety.auto_rearm_after_s` (never after
//! an operator stop). Defaults and ranges: `docs/config.md` (`[safety]`, `[realtime]`);
//! the fault behaviour end to end: `docs/reliability.md`.
//!
//! `lost_frames` ([`StatusFrame::lost_frames`]) counts sensor `seq` values never delivered to
//! the controller: the gaps between delivered frames that were in order (accepted, or
//! refused only for their values: non-finite, out of range, flagged, frozen). A frame
//! overwritten in the one-frame sensor buffer before the controller took it is lost; a
//! refused duplicate, out-of-order or jumping frame is not (it is a rejection instead).
//!
//! # How the controller ends
//!
//! On SIGINT/SIGTERM, on a sensor frame flagged [`STATUS_END_OF_RUN`] (after answering it),
//! or — lockstep — after `realtime.lockstep_timeout_s` without a sensor frame, also before
//! the first one: it then enters SafeHold(sensor_stale), announces it, publishes a status
//! frame, the `Stopped` frame, writes its outputs (`controller_summary.json` with `ended` =
//! `lockstep_timeout`) and exits with status 4. An iceoryx2 failure ends it with status 1.
//!
//! # Compatibility rules
//!
//! iceoryx2 0.10 lets two peers share a service only if the payload's type name, size and
//! variant match, and the opener's alignment is ≤ the creator's. It does **not** compare field
//! layouts. So: any change to a field (order, type, meaning, unit) bumps [`LAYOUT_VERSION`]
//! *and* the `.vN` suffix of every changed type name, which makes old and new peers fail
//! loudly with `IncompatibleTypes` instead of misreading each other's bytes. A reader
//! should still check `layout_version` and `axis_count` (see [`SensorFrame::is_well_formed`]).
//!
//! When a service already exists with another version of a type (a peer of another ehactl
//! build made it), the opener reads the existing service's payload type name and says both,
//! e.g. `service "x/sensor" carries ehactl.SensorFrame.v3 (wire layout 3, another ehactl
//! build); this build speaks ehactl.SensorFrame.v4 (layout 4): stop the other peer or use
//! another --prefix` ([`crate::ipc::services`]).
//!
//! Layout 4 (from layout 3): [`MAX_AXES`] = 16 slots instead of 4 in every frame (the sizes
//! below); [`CommandFrame`] gained `fault_axis` and `_reserved` after `fault_code` (its axes
//! moved from offset 48 to 56); [`StatusFrame`] gained `fault_axis`, `_reserved` and the
//! per-axis [`StatusAxis`] slots at its end. Every type name ends in `.v4`.
//!
//! # Byte layout (for C, Python `ctypes`, and other third parties)
//!
//! All offsets and sizes in bytes. Byte order is the host's native order: little-endian on
//! x86-64 and AArch64 Linux, the only targets supported (iceoryx2 shares memory between
//! processes of one machine; mixed 32/64-bit peers are not supported). `f64` is IEEE-754
//! binary64, `u32`/`u64` unsigned. No field is implicitly padded; fields named `_reserved`
//! are explicit padding, written as zero and ignored on reading. Times are
//! `CLOCK_MONOTONIC` nanoseconds of the machine both processes run on.
//!
//! ## `SensorAxis` — type name `ehactl.SensorAxis.v4`, size 32, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | f64 | `y_m` | piston position \[m\] |
//! | 8 | f64 | `p_l_pa` | load pressure `P_L` \[Pa\] |
//! | 16 | f64 | `v_e_v` | spool signal `v_e` \[V\] |
//! | 24 | u32 | `status` | bit set, `STATUS_*` constants |
//! | 28 | u32 | `_reserved` | zero |
//!
//! Status bits: bit 0 [`STATUS_SAFE_COMMAND_LATCHED`] (the I/O side applies its safe command
//! because no new command `seq` arrived in time, latched), bit 1 [`STATUS_SIMULATED`] (the
//! sample comes from the simulated plant), bit 2 [`STATUS_SENSOR_FAULT`] (the driver flags
//! this axis's reading as invalid), bit 3 [`STATUS_END_OF_RUN`] (the last sample of a finite
//! run). Other bits are reserved, zero.
//!
//! ## `SensorFrame` — service `{prefix}/sensor`, type name `ehactl.SensorFrame.v4`, size 536, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `axis_count` | axes in use, 1..=16 |
//! | 8 | u64 | `seq` | +1 per frame |
//! | 16 | u64 | `t_sample_ns` | sample instant, `CLOCK_MONOTONIC` \[ns\] |
//! | 24 | `SensorAxis[16]` | `axes` | 16 × 32 bytes (axis `i` at `24 + 32·i`) |
//!
//! ## `CommandAxis` — type name `ehactl.CommandAxis.v4`, size 8, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | f64 | `u_v` | valve command \[V\], saturated |
//!
//! ## `CommandFrame` — service `{prefix}/command`, type name `ehactl.CommandFrame.v4`, size 184, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `axis_count` | axes in use, 1..=16 |
//! | 8 | u64 | `seq` | +1 per command frame published (answers, announcements, `Stopped`) |
//! | 16 | u64 | `sample_seq` | `seq` of the sensor frame this command answers; `u64::MAX` ([`NO_SAMPLE`]) answers none |
//! | 24 | u64 | `t_sample_ns` | that sensor frame's `t_sample_ns` \[ns\]; 0 when `sample_seq` = [`NO_SAMPLE`] |
//! | 32 | u64 | `t_command_ns` | instant taken just before the command was handed to iceoryx2, `CLOCK_MONOTONIC` \[ns\]; the telemetry frame of the cycle carries the same value |
//! | 40 | u32 | `controller_state` | [`ControllerState`]: 0 Starting, 1 Armed, 2 Running, 3 SafeHold, 4 Stopped |
//! | 44 | u32 | `fault_code` | [`FaultCode`]: 0 in `Running`; otherwise the latched SafeHold reason, or the last one (0 if none) |
//! | 48 | u32 | `fault_axis` | the axis (0-based) whose measurement, command or observer caused `fault_code`; `u32::MAX` ([`NO_AXIS`]) when the fault concerns the whole rig (stale input, overruns, operator stop) or there is none |
//! | 52 | u32 | `_reserved` | zero |
//! | 56 | `CommandAxis[16]` | `axes` | 16 × 8 bytes (axis `i` at `56 + 8·i`) |
//!
//! ## `TelemetryAxis` — type name `ehactl.TelemetryAxis.v4`, size 168, align 8
//!
//! 21 × f64, in this order (offset = 8 × index). Gains `m_*` are in the units of reading A
//! of the observer (`docs/maths.md`): m/s³, Pa/s², V/s³.
//!
//! | offset | field | unit / meaning |
//! |---:|---|---|
//! | 0 | `ref_y_m` | reference position \[m\] |
//! | 8 | `ref_y_dot_m_s` | reference velocity [m/s] |
//! | 16 | `y_hat_m` | estimated position \[m\] |
//! | 24 | `y_dot_hat_m_s` | estimated velocity [m/s] |
//! | 32 | `p_l_hat_pa` | estimated load pressure \[Pa\] |
//! | 40 | `v_e_hat_v` | estimated spool signal \[V\] |
//! | 48 | `v_e_dot_hat_v_s` | estimated spool-signal rate [V/s] |
//! | 56 | `x3_hat_m_s2` | acceleration fed to the controller, `x̂₃` [m/s²] |
//! | 64 | `phi2_hat_m_s2` | disturbance estimate `φ̂₂` [m/s²] |
//! | 72 | `phi3_hat_pa_s` | disturbance estimate `φ̂₃` [Pa/s] |
//! | 80 | `phi5_hat_v_s2` | disturbance estimate `φ̂₅` [V/s²] |
//! | 88 | `m_y` | observer gain `M` of the y channel [m/s³] |
//! | 96 | `m_p_l` | observer gain `M` of the P_L channel [Pa/s²] |
//! | 104 | `m_v_e` | observer gain `M` of the v_e channel [V/s³] |
//! | 112 | `s_m_s2` | sliding variable `S` [m/s²] |
//! | 120 | `q_m_s3` | switching gain `Q` [m/s³] |
//! | 128 | `phi_bl_m_s2` | boundary layer `φ` [m/s²] (0 = sign) |
//! | 136 | `d_hat_m_s3` | NDO disturbance estimate `D̂` [m/s³] |
//! | 144 | `d_f_m_s3` | reference disturbance `D_f` [m/s³] |
//! | 152 | `bias_filtered_v` | low-passed spool-bias estimate `v̂_e0ᶠ` \[V\] |
//! | 160 | `u_v` | command sent \[V\] |
//!
//! ## `TelemetryFrame` — service `{prefix}/telemetry`, type name `ehactl.TelemetryFrame.v4`, size 2752, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `axis_count` | axes in use, 1..=16 |
//! | 8 | u64 | `seq` | +1 per telemetry frame (its own count, not the command's); a reader detects lost frames by gaps |
//! | 16 | u64 | `sample_seq` | `seq` of the sensor frame used |
//! | 24 | u64 | `t_sample_ns` | that sensor frame's `t_sample_ns` \[ns\] |
//! | 32 | u64 | `t_wake_ns` | controller wake-up instant \[ns\] |
//! | 40 | u64 | `t_taken_ns` | instant the sensor frame was taken from the service \[ns\] |
//! | 48 | u64 | `t_command_ns` | the cycle's command frame's `t_command_ns` (the same instant) \[ns\] |
//! | 56 | u32 | `param_version` | version of the parameter set this cycle's command was computed with (0 = the start-up set; +1 per live change taken) |
//! | 60 | u32 | `param_changes` | live parameter changes taken so far (requests and `[[schedule]]` entries) |
//! | 64 | `TelemetryAxis[16]` | `axes` | 16 × 168 bytes (axis `i` at `64 + 168·i`) |
//!
//! ## `StatusFrame` — service `{prefix}/status`, type name `ehactl.StatusFrame.v4`, size 640, align 8
//!
//! The controller's state and counters, published every `safety.status_every_cycles` cycles,
//! on every state change, and while idle every status period (latest value: a reader sees
//! the newest; a reader that connects late gets the last one with the next publication).
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `state` | [`ControllerState`] |
//! | 8 | u32 | `fault_code` | [`FaultCode`] of the latched SafeHold (or of the last one, once re-armed), 0 = none |
//! | 12 | u32 | `axis_count` | axes of the last accepted frame |
//! | 16 | u64 | `seq` | +1 per status frame |
//! | 24 | u64 | `t_status_ns` | publish instant \[ns\] |
//! | 32 | u64 | `last_sample_seq` | `seq` of the last accepted sensor frame |
//! | 40 | u64 | `cycles` | loop cycles so far |
//! | 48 | u64 | `stale_cycles` | cycles without a new sensor frame |
//! | 56 | u64 | `rejected_frames` | sensor frames refused (sum of `rejections`) |
//! | 64 | u64 | `lost_frames` | sensor `seq` values never delivered (see "What the controller accepts") |
//! | 72 | u64 | `overruns` | cycles that ended after the next period began |
//! | 80 | u64 | `skipped_periods` | periods skipped by the overrun policy |
//! | 88 | u64 | `deadline_misses` | commands later than the deadline budget |
//! | 96 | u64 | `state_changes` | state transitions |
//! | 104 | u64 | `safe_holds` | entries into SafeHold |
//! | 112 | u64 | `rearms` | re-arms (operator or automatic) |
//! | 120 | u64 | `compute_last_ns` | compute time of the last cycle \[ns\] |
//! | 128 | u64 | `compute_max_ns` | largest compute time \[ns\] |
//! | 136 | u64 | `wake_late_max_ns` | largest wake-up lateness (timer mode) \[ns\] |
//! | 144 | u64\[9\] | `rejections` | refusals per class: layout, non-finite, out of range, duplicate, out of order, jump, time backwards, frozen, flagged by the driver |
//! | 216 | u32 | `recorder` | [`RecorderState`]: 0 none, 1 recording, 2 behind (dropping), 3 failed (cannot write), 4 lost (no acknowledgement) |
//! | 220 | u32 | `param_version` | version of the parameter set in force (0 = the start-up set) |
//! | 224 | u64 | `journal_dropped` | journal frames the recorder may lack (published while its queue was full or it was lost) |
//! | 232 | u64 | `param_changes` | live parameter changes taken so far |
//! | 240 | u64 | `param_ramp_left` | samples the bumpless ramp of the last change still blends over (0 = the new set alone is in force) |
//! | 248 | u32 | `fault_axis` | the axis (0-based) that caused `fault_code`, or `u32::MAX` ([`NO_AXIS`]) when no single axis did or there is none |
//! | 252 | u32 | `_reserved` | zero |
//! | 256 | `StatusAxis[16]` | `axes` | 16 × 24 bytes (axis `i` at `256 + 24·i`); only the first `axis_count` are meaningful |
//!
//! ### `StatusAxis` — type name `ehactl.StatusAxis.v4`, size 24, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | f64 | `err_abs_max_m` | largest tracking error `\|y_ref − y\|` of the frames stepped since the previous status frame (0 if none) \[m\] |
//! | 8 | f64 | `u_v` | the axis's last command \[V\] |
//! | 16 | u32 | `refused` | sensor frames refused for this axis's values so far (non-finite, out of range, flagged by the driver) |
//! | 20 | u32 | `faults` | SafeHolds this axis caused so far (a measurement or command limit, its observer) |
//!
//! ## `ControlFrame` — service `{prefix}/control`, type name `ehactl.ControlFrame.v4`, size 24, align 8
//!
//! Operator requests to the controller (`ehactl rearm`, `ehactl stop`), read at the cycle
//! boundary (in lockstep at every poll, idle or not). The controller's queue holds 4 frames
//! (a fifth sent before it reads overwrites the oldest). It handles every queued frame in
//! arrival order: a frame with another `layout_version` is dropped, and counted in the
//! controller's summary (`request_counts.wrong_version`; the status frame has no field for
//! it); a `request_id` among the last 8 ids acted on is ignored (`request_counts.repeated`),
//! so a tool may resend one request until the status shows its effect; any other frame is
//! acted on once — re-arm leaves SafeHold (and does nothing in another state), stop enters
//! SafeHold(operator_stop) from Armed or Running. An unknown `request` code is ignored
//! (its id is remembered). The state change is announced (see above).
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `request` | [`ControlRequest`]: 1 re-arm, 2 stop (SafeHold, operator stop) |
//! | 8 | u64 | `request_id` | chosen by the sender; an id among the last 8 acted on is ignored |
//! | 16 | u64 | `t_request_ns` | send instant \[ns\] |
//!
//! ## `ControlNote` — service `{prefix}/control_log`, type name `ehactl.ControlNote.v4`, size 96, align 8
//!
//! Who sent a control request, sender → recorders: `ehactl stop`/`rearm` and the lab gateway
//! publish one note for a request before its first [`ControlFrame`] (the controller never reads
//! it; the frame stays what the real-time loop takes). The recorder writes it to
//! `/ehactl/events` (kind `request`), beside the journal's record of the request acted on,
//! matched by `request_id`. No history: a note reaches the recorders attached when it is sent.
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `request` | [`ControlRequest`]: 1 re-arm, 2 stop |
//! | 8 | u64 | `request_id` | the request's `request_id` |
//! | 16 | u64 | `t_request_ns` | the request's send instant \[ns\] |
//! | 24 | u32 | `who_len` | valid bytes of `who` |
//! | 28 | u32 | `_reserved` | zero |
//! | 32 | u8\[64\] | `who` | who asks (`user@host pid N`; through the lab gateway `zenoh:<user> <who>`) |
//!
//! ## `JournalFrame` — service `{prefix}/journal`, type name `ehactl.JournalFrame.v4`, size 864, align 8
//!
//! Everything the controller's core was given in one step of its loop, for recorders: with
//! these frames in order `ehactl replay` reproduces every command exactly. One frame per step
//! in which something reached the core (a frame taken, a stale cycle, operator requests, the
//! lockstep timeout, the start, the end). The service keeps no history; its queue is the
//! recorder's (`record.queue_s` × the sample rate). In lockstep the controller waits for a
//! recorder that acknowledges (`{prefix}/record_ack`) before it would overwrite an
//! unread frame, at most `record.wait_s`; in timer and triggered modes it never waits.
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `events` | bits: 0 connected (Starting → Armed), 1 frame taken, 2 stale cycle, 3 overrun checked, 4 overran, 5 lockstep input timeout, 6 finished (last frame), 7 more requests than fit, 8 a live parameter change handed to the core at this step's cycle boundary, before its frame ([`JOURNAL_PARAMS`]) |
//! | 8 | u64 | `seq` | +1 per journal frame, from 0 |
//! | 16 | u64 | `cycles` | the core's loop cycles after this step |
//! | 24 | u64 | `t_wake_ns` | wake-up of the step \[ns\] |
//! | 32 | u64 | `t_taken_ns` | when the sensor frame was taken (or the step ran) \[ns\] |
//! | 40 | u32 | `request_count` | valid entries of `requests`, 0..=4 |
//! | 44 | u32 | `param_version` | the parameter set's version after this step (with bit 8: the version of the change handed over) |
//! | 48 | `ControlFrame[4]` | `requests` | operator requests handed to the core in this step, in order (before the frame) |
//! | 144 | `SensorFrame` | `sensor` | the sensor frame taken, as received (zero without bit 1), 536 bytes |
//! | 680 | `CommandFrame` | `command` | its answer, as sent (zero without bit 1), 184 bytes |
//!
//! ## `PlantFrame` — service `{prefix}/plant`, type name `ehactl.PlantFrame.v4`, size 408, align 8
//!
//! The simulated plant's truth per period, for recorders (a rig has no such frame). Axis
//! `PlantAxis` (size 24): `y_true_m` f64 (true position before sensor noise \[m\]),
//! `u_applied_v` f64 (command applied over the period \[V\]), `latched` u32 (1 while the
//! plant's watchdog holds its safe command), `_reserved` u32.
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `axis_count` | axes in use, 1..=16 |
//! | 8 | u64 | `seq` | the sample's `seq` |
//! | 16 | u64 | `t_sample_ns` | the sample's `t_sample_ns` \[ns\] |
//! | 24 | `PlantAxis[16]` | `axes` | 16 × 24 bytes (axis `i` at `24 + 24·i`) |
//!
//! ## `RecorderAck` — service `{prefix}/record_ack`, type name `ehactl.RecorderAck.v4`, size 48, align 8
//!
//! The recorder's acknowledgement (latest value), recorder → controller.
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `state` | [`RecorderState`]: 1 recording, 3 failed (cannot write) |
//! | 8 | u64 | `seq` | newest journal `seq` taken from the queue; `u64::MAX` ([`NO_JOURNAL`]) before the first |
//! | 16 | u64 | `queue_frames` | the recorder's journal queue \[frames\] |
//! | 24 | u64 | `gaps` | journal frames found missing |
//! | 32 | u64 | `ack_seq` | +1 per acknowledgement |
//! | 40 | u64 | `t_ack_ns` | publish instant \[ns\] |
//!
//! ## The parameter service's types
//!
//! `{prefix}/param` is an iceoryx2 **request-response** service (request `ParamRequest`,
//! response `ParamResponse`, no user headers; one server, the controller's parameter thread;
//! up to 8 clients, 2 requests in flight each, 32 responses buffered per request: both sides
//! request exactly these limits). `{prefix}/param_log` is publish-subscribe (`ParamLog`,
//! history 8, buffer 64, one publisher). Text fields are UTF-8 with an explicit length, the
//! rest of the array zero; see [`param`] and `docs/parameters.md`.
//!
//! ### `ParamRequest` — type name `ehactl.ParamRequest.v4`, size 2144, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 (another version is refused `malformed`) |
//! | 4 | u32 | `op` | [`ParamOp`]: 1 list, 2 get, 3 set |
//! | 8 | u64 | `request_id` | chosen by the client; echoed in every response |
//! | 16 | u64 | `t_request_ns` | send instant, `CLOCK_MONOTONIC` \[ns\] |
//! | 24 | u32 | `who_len` | valid bytes of `who` |
//! | 28 | u32 | `text_len` | valid bytes of `text` |
//! | 32 | u8\[64\] | `who` | who asks (`user@host pid N`), recorded with the change |
//! | 96 | u8\[2048\] | `text` | set: one `[axis.]key=value` per line (TOML values); get: one key per line; list: key prefixes per line, or nothing |
//!
//! ### `ParamResponse` — type name `ehactl.ParamResponse.v4`, size 4144, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `kind` | [`ParamReply`]: 1 entries (more follow), 2 accepted, 3 refused, 4 done (the last of a list/get) |
//! | 8 | u64 | `request_id` | the request's `request_id` |
//! | 16 | u32 | `refusal` | [`ParamRefusal`]: 0 none, 1 malformed, 2 unknown_key, 3 out_of_range, 4 not_live, 5 cross_field, 6 state_forbids |
//! | 20 | u32 | `version` | the parameter set's version in force after the request |
//! | 24 | u64 | `first_seq` | accepted: `seq` of the first sensor frame computed with the change ([`NO_SAMPLE`] if none came within 2 s) |
//! | 32 | u64 | `t_first_ns` | accepted: when that frame was taken \[ns\] (0 if none) |
//! | 40 | u32 | `part` | +1 per response of one request, from 0 |
//! | 44 | u32 | `text_len` | valid bytes of `text` |
//! | 48 | u8\[4096\] | `text` | entries: JSON lines `{"key","unit","range","value","live","ramp_s","doc"}`; done: `{"entries","version"}`; accepted: `{"version","first_seq","changes":[{"key","axis","old","new"}]}`; refused: `{"refusal","reason"}` |
//!
//! ### `ParamLog` — service `{prefix}/param_log`, type name `ehactl.ParamLog.v4`, size 4216, align 8
//!
//! | offset | type | field | unit / meaning |
//! |---:|---|---|---|
//! | 0 | u32 | `layout_version` | [`LAYOUT_VERSION`] = 4 |
//! | 4 | u32 | `source` | [`ParamSource`]: 1 a `set` request, 2 the config's `[[schedule]]` |
//! | 8 | u32 | `version` | the version the change made active |
//! | 12 | u32 | `who_len` | valid bytes of `who` |
//! | 16 | u64 | `first_seq` | `seq` of the first sensor frame computed with it ([`NO_SAMPLE`] if none) |
//! | 24 | u64 | `t_request_ns` | the request's send instant (0 for a scheduled change) \[ns\] |
//! | 32 | u64 | `t_first_ns` | when that first frame was taken (0 if none) \[ns\] |
//! | 40 | u64 | `request_id` | the request's `request_id` (0 for a scheduled change) |
//! | 48 | u8\[64\] | `who` | who asked, as the request said |
//! | 112 | u32 | `text_len` | valid bytes of `text` |
//! | 116 | u32 | `_reserved` | zero |
//! | 120 | u8\[4096\] | `text` | JSON `{"version","first_seq","changes":[{"key","axis","old","new"}]}`, values as TOML text |
//!
//! ## Python mirror (sketch)
//!
//! ```text
//! class SensorAxis(ctypes.Structure):
//!     _fields_ = [("y_m", ctypes.c_double), ("p_l_pa", ctypes.c_double),
//!                 ("v_e_v", ctypes.c_double), ("status", ctypes.c_uint32),
//!                 ("_reserved", ctypes.c_uint32)]
//!
//! class SensorFrame(ctypes.Structure):
//!     _fields_ = [("layout_version", ctypes.c_uint32), ("axis_count", ctypes.c_uint32),
//!                 ("seq", ctypes.c_uint64), ("t_sample_ns", ctypes.c_uint64),
//!                 ("axes", SensorAxis * 16)]
//!     @staticmethod
//!     def type_name() -> str:
//!         return "ehactl.SensorFrame.v4"
//! ```
//!
//! and check `ctypes.sizeof(SensorFrame) == 536` before opening the service.

/// Axis slots in every frame; `axis_count` says how many are used.
pub const MAX_AXES: usize = 16;

/// Value of `layout_version` in every frame this build writes. Bumped with the `.vN` suffix of
/// the type names whenever any wire type changes.
pub const LAYOUT_VERSION: u32 = 4;

/// [`CommandFrame::sample_seq`] of a command that answers no sample (the controller's
/// announcements of state changes and its last frame, `Stopped`).
pub const NO_SAMPLE: u64 = u64::MAX;

/// [`CommandFrame::fault_axis`] and [`StatusFrame::fault_axis`] when no single axis caused the
/// fault (or there is none).
pub const NO_AXIS: u32 = u32::MAX;

/// [`SensorAxis::status`] bit: the I/O side applies its safe command (command timeout),
/// latched until it is reset there.
pub const STATUS_SAFE_COMMAND_LATCHED: u32 = 1 << 0;
/// [`SensorAxis::status`] bit: the sample comes from the simulated plant, not a rig.
pub const STATUS_SIMULATED: u32 = 1 << 1;
/// [`SensorAxis::status`] bit: the driver flags this axis's reading as invalid.
pub const STATUS_SENSOR_FAULT: u32 = 1 << 2;
/// [`SensorAxis::status`] bit: the last sample of a finite run (the simulated plant sets it so
/// the controller can end cleanly after answering it).
pub const STATUS_END_OF_RUN: u32 = 1 << 3;
/// All status bits defined (layout versions 1 and 2); others must be zero.
pub const STATUS_KNOWN_BITS: u32 =
    STATUS_SAFE_COMMAND_LATCHED | STATUS_SIMULATED | STATUS_SENSOR_FAULT | STATUS_END_OF_RUN;

/// The controller's state as published in [`CommandFrame::controller_state`] (docs/design.md §4).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControllerState {
    /// Process up, services being opened; the safe command is published.
    Starting = 0,
    /// Waiting for fresh, valid samples; the safe command is published.
    Armed = 1,
    /// Closed loop.
    Running = 2,
    /// A fault was detected; the safe command is published until re-armed.
    SafeHold = 3,
    /// Shut down on request; the safe command is published.
    Stopped = 4,
}

impl ControllerState {
    /// The state with wire value `v`, or `None` for an unknown value.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Starting),
            1 => Some(Self::Armed),
            2 => Some(Self::Running),
            3 => Some(Self::SafeHold),
            4 => Some(Self::Stopped),
            _ => None,
        }
    }

    /// The wire value.
    pub const fn as_u32(self) -> u32 {
        self as u32
    }
}

/// One axis of a [`SensorFrame`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorAxis {
    /// Piston position \[m\].
    pub y_m: f64,
    /// Load pressure `P_L` \[Pa\].
    pub p_l_pa: f64,
    /// Spool signal `v_e` \[V\].
    pub v_e_v: f64,
    /// `STATUS_*` bits.
    pub status: u32,
    /// Explicit padding, zero.
    pub _reserved: u32,
}

impl SensorAxis {
    /// All zero.
    pub const ZERO: Self = Self {
        y_m: 0.0,
        p_l_pa: 0.0,
        v_e_v: 0.0,
        status: 0,
        _reserved: 0,
    };

    /// True when every bit of `mask` is set in `status`.
    pub const fn has_status(&self, mask: u32) -> bool {
        self.status & mask == mask
    }
}

/// One sample of every axis, plant/bridge → controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Axes in use, `1..=MAX_AXES`.
    pub axis_count: u32,
    /// +1 per frame.
    pub seq: u64,
    /// Sample instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_sample_ns: u64,
    /// Axis slots; only the first `axis_count` are meaningful.
    pub axes: [SensorAxis; MAX_AXES],
}

impl SensorFrame {
    /// All zero except `layout_version`.
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            axis_count: 0,
            seq: 0,
            t_sample_ns: 0,
            axes: [SensorAxis::ZERO; MAX_AXES],
        }
    }

    /// Become a copy of `src` as far as it is meaningful: its header and its first
    /// `axis_count` axis slots — all of them if the count is 0 or beyond [`MAX_AXES`] (a
    /// frame refused for its layout keeps what it held, as the recording promises); the slots
    /// above are zero, clearing only those below `used` (the slots this frame may hold from
    /// before: the copy's cost follows the active axes, not `MAX_AXES`). Returns the new
    /// `used`. Real-time path.
    #[inline]
    pub fn copy_active_from(&mut self, src: &SensorFrame, used: usize) -> usize {
        let n = match src.axis_count as usize {
            0 => MAX_AXES,
            n => n.min(MAX_AXES),
        };
        self.layout_version = src.layout_version;
        self.axis_count = src.axis_count;
        self.seq = src.seq;
        self.t_sample_ns = src.t_sample_ns;
        self.axes[..n].copy_from_slice(&src.axes[..n]);
        let used = used.min(MAX_AXES);
        if used > n {
            for a in self.axes[n..used].iter_mut() {
                *a = SensorAxis::ZERO;
            }
        }
        n
    }

    /// The axes in use (`axis_count` clamped to [`MAX_AXES`]).
    pub fn active_axes(&self) -> &[SensorAxis] {
        &self.axes[..clamp_axes(self.axis_count)]
    }

    /// True for a frame of this layout version with `1..=MAX_AXES` axes.
    pub const fn is_well_formed(&self) -> bool {
        well_formed(self.layout_version, self.axis_count)
    }
}

/// One axis of a [`CommandFrame`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandAxis {
    /// Valve command \[V\], saturated.
    pub u_v: f64,
}

impl CommandAxis {
    /// All zero.
    pub const ZERO: Self = Self { u_v: 0.0 };
}

/// The controller's answer to one sensor frame, controller → plant/bridge.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Axes in use, `1..=MAX_AXES`.
    pub axis_count: u32,
    /// +1 per command frame published (answers, announcements, `Stopped`).
    pub seq: u64,
    /// `seq` of the sensor frame this command answers, or [`NO_SAMPLE`].
    pub sample_seq: u64,
    /// `t_sample_ns` of that sensor frame (0 for [`NO_SAMPLE`]) \[ns\].
    pub t_sample_ns: u64,
    /// Instant taken just before the send, `CLOCK_MONOTONIC` \[ns\]; the cycle's telemetry frame
    /// carries the same value.
    pub t_command_ns: u64,
    /// [`ControllerState`] as `u32`.
    pub controller_state: u32,
    /// 0 = no fault, otherwise the SafeHold reason code.
    pub fault_code: u32,
    /// The axis whose measurement, command or observer caused the fault of `fault_code`
    /// (0-based), or [`NO_AXIS`] when the fault concerns the whole rig (stale input, overruns,
    /// an operator stop) or there is none. Every axis holds the safe command whichever faulted.
    pub fault_axis: u32,
    /// Explicit padding, zero.
    pub _reserved: u32,
    /// Axis slots; only the first `axis_count` are meaningful.
    pub axes: [CommandAxis; MAX_AXES],
}

impl CommandFrame {
    /// All zero except `layout_version` (state `Starting`, no fault).
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            axis_count: 0,
            seq: 0,
            sample_seq: 0,
            t_sample_ns: 0,
            t_command_ns: 0,
            controller_state: ControllerState::Starting.as_u32(),
            fault_code: 0,
            fault_axis: NO_AXIS,
            _reserved: 0,
            axes: [CommandAxis::ZERO; MAX_AXES],
        }
    }

    /// The axes in use (`axis_count` clamped to [`MAX_AXES`]).
    pub fn active_axes(&self) -> &[CommandAxis] {
        &self.axes[..clamp_axes(self.axis_count)]
    }

    /// The decoded controller state, `None` for an unknown value.
    pub const fn state(&self) -> Option<ControllerState> {
        ControllerState::from_u32(self.controller_state)
    }

    /// True for a frame of this layout version with `1..=MAX_AXES` axes.
    pub const fn is_well_formed(&self) -> bool {
        well_formed(self.layout_version, self.axis_count)
    }
}

/// One axis of a [`TelemetryFrame`]: the cycle's estimates, gains and controller internals.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetryAxis {
    /// Reference position \[m\].
    pub ref_y_m: f64,
    /// Reference velocity [m/s].
    pub ref_y_dot_m_s: f64,
    /// Estimated position `ŷ` \[m\].
    pub y_hat_m: f64,
    /// Estimated velocity `ŷ̇` [m/s].
    pub y_dot_hat_m_s: f64,
    /// Estimated load pressure `P̂_L` \[Pa\].
    pub p_l_hat_pa: f64,
    /// Estimated spool signal `v̂_e` \[V\].
    pub v_e_hat_v: f64,
    /// Estimated spool-signal rate `v̂̇_e` [V/s].
    pub v_e_dot_hat_v_s: f64,
    /// Acceleration fed to the controller `x̂₃` [m/s²].
    pub x3_hat_m_s2: f64,
    /// Disturbance estimate `φ̂₂` [m/s²].
    pub phi2_hat_m_s2: f64,
    /// Disturbance estimate `φ̂₃` [Pa/s].
    pub phi3_hat_pa_s: f64,
    /// Disturbance estimate `φ̂₅` [V/s²].
    pub phi5_hat_v_s2: f64,
    /// Observer gain `M` of the y channel [m/s³].
    pub m_y: f64,
    /// Observer gain `M` of the P_L channel [Pa/s²].
    pub m_p_l: f64,
    /// Observer gain `M` of the v_e channel [V/s³].
    pub m_v_e: f64,
    /// Sliding variable `S` [m/s²].
    pub s_m_s2: f64,
    /// Switching gain `Q` [m/s³].
    pub q_m_s3: f64,
    /// Boundary layer `φ` [m/s²] (0 = sign).
    pub phi_bl_m_s2: f64,
    /// NDO disturbance estimate `D̂` [m/s³].
    pub d_hat_m_s3: f64,
    /// Reference disturbance `D_f` [m/s³].
    pub d_f_m_s3: f64,
    /// Low-passed spool-bias estimate `v̂_e0ᶠ` \[V\].
    pub bias_filtered_v: f64,
    /// Command sent \[V\].
    pub u_v: f64,
}

impl TelemetryAxis {
    /// All zero.
    pub const ZERO: Self = Self {
        ref_y_m: 0.0,
        ref_y_dot_m_s: 0.0,
        y_hat_m: 0.0,
        y_dot_hat_m_s: 0.0,
        p_l_hat_pa: 0.0,
        v_e_hat_v: 0.0,
        v_e_dot_hat_v_s: 0.0,
        x3_hat_m_s2: 0.0,
        phi2_hat_m_s2: 0.0,
        phi3_hat_pa_s: 0.0,
        phi5_hat_v_s2: 0.0,
        m_y: 0.0,
        m_p_l: 0.0,
        m_v_e: 0.0,
        s_m_s2: 0.0,
        q_m_s3: 0.0,
        phi_bl_m_s2: 0.0,
        d_hat_m_s3: 0.0,
        d_f_m_s3: 0.0,
        bias_filtered_v: 0.0,
        u_v: 0.0,
    };
}

/// One controller cycle for recorders, controller → telemetry readers.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetryFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Axes in use, `1..=MAX_AXES`.
    pub axis_count: u32,
    /// +1 per telemetry frame; readers detect lost frames by gaps.
    pub seq: u64,
    /// `seq` of the sensor frame used.
    pub sample_seq: u64,
    /// `t_sample_ns` of that sensor frame \[ns\].
    pub t_sample_ns: u64,
    /// Controller wake-up instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_wake_ns: u64,
    /// Instant the sensor frame was taken from the service \[ns\].
    pub t_taken_ns: u64,
    /// The cycle's command frame's `t_command_ns` (the same instant) \[ns\].
    pub t_command_ns: u64,
    /// The version of the parameter set this cycle was computed with (0: as started).
    pub param_version: u32,
    /// Parameter changes taken so far (live requests and scheduled changes).
    pub param_changes: u32,
    /// Axis slots; only the first `axis_count` are meaningful.
    pub axes: [TelemetryAxis; MAX_AXES],
}

impl TelemetryFrame {
    /// All zero except `layout_version`.
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            axis_count: 0,
            seq: 0,
            sample_seq: 0,
            t_sample_ns: 0,
            t_wake_ns: 0,
            t_taken_ns: 0,
            t_command_ns: 0,
            param_version: 0,
            param_changes: 0,
            axes: [TelemetryAxis::ZERO; MAX_AXES],
        }
    }

    /// The axes in use (`axis_count` clamped to [`MAX_AXES`]).
    pub fn active_axes(&self) -> &[TelemetryAxis] {
        &self.axes[..clamp_axes(self.axis_count)]
    }

    /// True for a frame of this layout version with `1..=MAX_AXES` axes.
    pub const fn is_well_formed(&self) -> bool {
        well_formed(self.layout_version, self.axis_count)
    }
}

/// Why the controller is in (or last entered) SafeHold: [`CommandFrame::fault_code`] and
/// [`StatusFrame::fault_code`] (docs/design.md §4).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultCode {
    /// No fault.
    None = 0,
    /// No new sensor `seq` for `safety.stale_after_cycles` cycles.
    SensorStale = 1,
    /// `safety.trip_after` sensor frames in a row refused by the input validation.
    SensorInvalid = 2,
    /// A measured position outside `safety.limits`.
    PositionLimit = 3,
    /// A measured load pressure outside `safety.limits`.
    PressureLimit = 4,
    /// A computed command outside `safety.limits` or not finite.
    CommandLimit = 5,
    /// The observer refused the sample (non-finite or diverged state).
    ObserverDiverged = 6,
    /// `safety.overrun_trip_after` overruns in a row.
    Overruns = 7,
    /// The operator asked for a stop (`ehactl stop`).
    OperatorStop = 8,
}

impl FaultCode {
    /// Every code, in wire order.
    pub const ALL: [FaultCode; 9] = [
        Self::None,
        Self::SensorStale,
        Self::SensorInvalid,
        Self::PositionLimit,
        Self::PressureLimit,
        Self::CommandLimit,
        Self::ObserverDiverged,
        Self::Overruns,
        Self::OperatorStop,
    ];

    /// The code with wire value `v`, or `None` for an unknown value.
    pub const fn from_u32(v: u32) -> Option<Self> {
        if (v as usize) < Self::ALL.len() {
            Some(Self::ALL[v as usize])
        } else {
            None
        }
    }

    /// A short name (`sensor_stale`, …).
    pub const fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::SensorStale => "sensor_stale",
            Self::SensorInvalid => "sensor_invalid",
            Self::PositionLimit => "position_limit",
            Self::PressureLimit => "pressure_limit",
            Self::CommandLimit => "command_limit",
            Self::ObserverDiverged => "observer_diverged",
            Self::Overruns => "overruns",
            Self::OperatorStop => "operator_stop",
        }
    }
}

/// The controller's state and counters, controller → monitors (non-RT readers).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ControllerState`] as `u32`.
    pub state: u32,
    /// [`FaultCode`] as `u32`.
    pub fault_code: u32,
    /// Axes of the last accepted frame.
    pub axis_count: u32,
    /// +1 per status frame.
    pub seq: u64,
    /// Publish instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_status_ns: u64,
    /// `seq` of the last accepted sensor frame.
    pub last_sample_seq: u64,
    /// Loop cycles so far.
    pub cycles: u64,
    /// Cycles without a new sensor frame.
    pub stale_cycles: u64,
    /// Sensor frames refused.
    pub rejected_frames: u64,
    /// Sensor `seq` gaps.
    pub lost_frames: u64,
    /// Cycles that ended after the next period began.
    pub overruns: u64,
    /// Periods skipped by the overrun policy.
    pub skipped_periods: u64,
    /// Commands later than the deadline budget.
    pub deadline_misses: u64,
    /// State transitions.
    pub state_changes: u64,
    /// Entries into SafeHold.
    pub safe_holds: u64,
    /// Re-arms.
    pub rearms: u64,
    /// Compute time of the last cycle \[ns\].
    pub compute_last_ns: u64,
    /// Largest compute time \[ns\].
    pub compute_max_ns: u64,
    /// Largest wake-up lateness \[ns\].
    pub wake_late_max_ns: u64,
    /// Refusals per class (see the byte table).
    pub rejections: [u64; 9],
    /// [`RecorderState`] as `u32`: what the controller knows of the recorder.
    pub recorder: u32,
    /// The version of the active parameter set (0: as started; +1 per change taken).
    pub param_version: u32,
    /// Journal frames published while the recorder's queue was full as far as the
    /// controller knew (its acknowledgements lagged a whole queue behind), or with no
    /// recorder acknowledging although one had been there: frames the recording may lack.
    pub journal_dropped: u64,
    /// Parameter changes taken so far (live requests and scheduled changes).
    pub param_changes: u64,
    /// Samples left in the ramp (or reference blend) of the last change; 0 when settled.
    pub param_ramp_left: u64,
    /// The axis that caused the fault of `fault_code` (0-based), or [`NO_AXIS`].
    pub fault_axis: u32,
    /// Explicit padding, zero.
    pub _reserved: u32,
    /// Per-axis state; only the first `axis_count` are meaningful.
    pub axes: [StatusAxis; MAX_AXES],
}

/// One axis of a [`StatusFrame`]: what the axis did since the previous status frame, and what
/// it caused so far.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusAxis {
    /// Largest tracking error `|y_ref − y|` of the frames stepped since the previous status
    /// frame (0 if none) \[m\].
    pub err_abs_max_m: f64,
    /// The axis's last command \[V\].
    pub u_v: f64,
    /// Sensor frames refused for this axis's values so far (non-finite, out of range, flagged
    /// by the driver).
    pub refused: u32,
    /// SafeHolds this axis caused so far (a measurement or command limit, its observer).
    pub faults: u32,
}

impl StatusAxis {
    /// All zero.
    pub const ZERO: Self = Self {
        err_abs_max_m: 0.0,
        u_v: 0.0,
        refused: 0,
        faults: 0,
    };
}

impl StatusFrame {
    /// All zero except `layout_version` (state `Starting`).
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            state: 0,
            fault_code: 0,
            axis_count: 0,
            seq: 0,
            t_status_ns: 0,
            last_sample_seq: 0,
            cycles: 0,
            stale_cycles: 0,
            rejected_frames: 0,
            lost_frames: 0,
            overruns: 0,
            skipped_periods: 0,
            deadline_misses: 0,
            state_changes: 0,
            safe_holds: 0,
            rearms: 0,
            compute_last_ns: 0,
            compute_max_ns: 0,
            wake_late_max_ns: 0,
            rejections: [0; 9],
            recorder: 0,
            param_version: 0,
            journal_dropped: 0,
            param_changes: 0,
            param_ramp_left: 0,
            fault_axis: NO_AXIS,
            _reserved: 0,
            axes: [StatusAxis::ZERO; MAX_AXES],
        }
    }
}

/// An operator request, [`ControlFrame::request`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControlRequest {
    /// Leave SafeHold: re-initialise and arm (ignored unless in SafeHold).
    Rearm = 1,
    /// Enter SafeHold with [`FaultCode::OperatorStop`].
    Stop = 2,
}

impl ControlRequest {
    /// The request with wire value `v`, or `None`.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Rearm),
            2 => Some(Self::Stop),
            _ => None,
        }
    }
}

/// An operator request, operator tools → controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ControlRequest`] as `u32`.
    pub request: u32,
    /// Chosen by the sender; an id among the last 8 the controller acted on is ignored.
    pub request_id: u64,
    /// Send instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_request_ns: u64,
}

/// Who sent a control request, senders → recorders (`{prefix}/control_log`; see the
/// `ControlNote` section). Never read by the controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlNote {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ControlRequest`] as `u32`.
    pub request: u32,
    /// The request's `request_id`.
    pub request_id: u64,
    /// The request's send instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_request_ns: u64,
    /// Valid bytes of `who`.
    pub who_len: u32,
    /// Zero.
    pub _reserved: u32,
    /// Who asks (UTF-8, cut at a character boundary).
    pub who: [u8; PARAM_WHO],
}

impl ControlNote {
    /// The note of `frame`, sent by `who` (cut at [`PARAM_WHO`] bytes).
    pub fn new(frame: &ControlFrame, who: &str) -> Self {
        let mut n = Self {
            layout_version: LAYOUT_VERSION,
            request: frame.request,
            request_id: frame.request_id,
            t_request_ns: frame.t_request_ns,
            who_len: 0,
            _reserved: 0,
            who: [0; PARAM_WHO],
        };
        n.who_len = param::put_text(&mut n.who, who);
        n
    }

    /// Who asked (lossy: invalid UTF-8 replaced, a too long `who_len` clamped).
    pub fn who(&self) -> String {
        param::lossy(&self.who, self.who_len)
    }
}

/// What the controller knows of the recorder, [`StatusFrame::recorder`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RecorderState {
    /// No recorder has acknowledged a journal frame (none attached, or not yet).
    #[default]
    None = 0,
    /// The recorder acknowledges within its queue.
    Recording = 1,
    /// Its acknowledgements lag a whole queue behind: journal frames are being overwritten
    /// (timer and triggered modes; lockstep waits instead).
    Behind = 2,
    /// The recorder reports that it cannot write (disk full, directory gone).
    Failed = 3,
    /// No acknowledgement for `record.lost_after_s` while frames were outstanding (the
    /// recorder stalled or died), or a lockstep wait ran out (`record.wait_s`).
    Lost = 4,
}

impl RecorderState {
    /// The state with wire value `v`, or `None`.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::None),
            1 => Some(Self::Recording),
            2 => Some(Self::Behind),
            3 => Some(Self::Failed),
            4 => Some(Self::Lost),
            _ => None,
        }
    }

    /// The name written in summaries and recordings.
    pub const fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Recording => "recording",
            Self::Behind => "behind",
            Self::Failed => "failed",
            Self::Lost => "lost",
        }
    }
}

/// [`JournalFrame::events`] bit: the services were opened, `Starting → Armed`.
pub const JOURNAL_CONNECTED: u32 = 1 << 0;
/// [`JournalFrame::events`] bit: a sensor frame was taken (`sensor`) and answered (`command`).
pub const JOURNAL_FRAME: u32 = 1 << 1;
/// [`JournalFrame::events`] bit: a cycle without a new frame (timer and triggered modes).
pub const JOURNAL_STALE: u32 = 1 << 2;
/// [`JournalFrame::events`] bit: the overrun check ran for this frame (timer and triggered).
pub const JOURNAL_OVERRUN_CHECKED: u32 = 1 << 3;
/// [`JournalFrame::events`] bit: the frame's command went out after the next period began.
pub const JOURNAL_OVERRAN: u32 = 1 << 4;
/// [`JournalFrame::events`] bit: lockstep, no frame for `realtime.lockstep_timeout_s`.
pub const JOURNAL_INPUT_TIMEOUT: u32 = 1 << 5;
/// [`JournalFrame::events`] bit: the controller's last journal frame (it is ending).
pub const JOURNAL_FINISHED: u32 = 1 << 6;
/// [`JournalFrame::events`] bit: more operator requests came in this step than
/// [`JOURNAL_REQUESTS`]; the later ones are missing from `requests`.
pub const JOURNAL_REQUESTS_OVERFLOW: u32 = 1 << 7;
/// [`JournalFrame::events`] bit: a parameter change was handed to the core at this step's
/// cycle boundary, before its frame ([`JournalFrame::param_version`] names it; the change itself
/// is on `{prefix}/param_log`).
pub const JOURNAL_PARAMS: u32 = 1 << 8;
/// All journal event bits.
pub const JOURNAL_KNOWN_BITS: u32 = (1 << 9) - 1;
/// Operator requests one journal frame holds.
pub const JOURNAL_REQUESTS: usize = 4;

/// Everything the controller's core was given in one step of its loop, controller →
/// recorders: with these frames in order, the core (and so every command) is reproduced
/// exactly by `ehactl replay`.
///
/// One frame per loop step in which something reached the core: a sensor frame taken (and its
/// answer), a stale cycle, operator requests, the lockstep input timeout, the start, the end.
/// Within one frame the core saw, in this order: `JOURNAL_CONNECTED`, the `requests`, then
/// the sensor frame (`JOURNAL_FRAME`, followed by the overrun check) or the stale cycle or the
/// input timeout.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JournalFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// `JOURNAL_*` bits.
    pub events: u32,
    /// +1 per journal frame, from 0; a recorder detects lost frames by gaps.
    pub seq: u64,
    /// The core's loop cycles after this step.
    pub cycles: u64,
    /// The step's wake-up instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_wake_ns: u64,
    /// When the sensor frame was taken (or the step ran) \[ns\].
    pub t_taken_ns: u64,
    /// Valid entries of `requests`.
    pub request_count: u32,
    /// With `JOURNAL_PARAMS`: the version of the parameter change handed to the core (0
    /// otherwise).
    pub param_version: u32,
    /// The operator requests handed to the core in this step, in arrival order.
    pub requests: [ControlFrame; JOURNAL_REQUESTS],
    /// The sensor frame taken, as received (all zero without `JOURNAL_FRAME`).
    pub sensor: SensorFrame,
    /// Its answer as sent (all zero without `JOURNAL_FRAME`).
    pub command: CommandFrame,
}

impl ControlFrame {
    /// All zero.
    pub const ZERO: Self = Self {
        layout_version: 0,
        request: 0,
        request_id: 0,
        t_request_ns: 0,
    };
}

impl JournalFrame {
    /// The `sensor` of a step without a frame: all zero, `layout_version` too.
    pub const ZERO_SENSOR: SensorFrame = {
        let mut sensor = SensorFrame::zeroed();
        sensor.layout_version = 0;
        sensor
    };

    /// The `command` of a step without a frame: all zero, `layout_version` too.
    pub const ZERO_COMMAND: CommandFrame = {
        let mut command = CommandFrame::zeroed();
        command.layout_version = 0;
        command
    };

    /// All zero except `layout_version`.
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            events: 0,
            seq: 0,
            cycles: 0,
            t_wake_ns: 0,
            t_taken_ns: 0,
            request_count: 0,
            param_version: 0,
            requests: [ControlFrame::ZERO; JOURNAL_REQUESTS],
            sensor: Self::ZERO_SENSOR,
            command: Self::ZERO_COMMAND,
        }
    }

    /// Whether `bit` (a `JOURNAL_*` constant) is set.
    pub const fn has(&self, bit: u32) -> bool {
        self.events & bit != 0
    }

    /// The valid requests.
    pub fn requests(&self) -> &[ControlFrame] {
        &self.requests[..(self.request_count as usize).min(JOURNAL_REQUESTS)]
    }
}

/// One axis of a [`PlantFrame`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantAxis {
    /// True piston position of the sample (before sensor noise) \[m\].
    pub y_true_m: f64,
    /// Command applied over the period that ends with the next sample \[V\].
    pub u_applied_v: f64,
    /// 1 while the plant's command watchdog holds its safe command latched, else 0.
    pub latched: u32,
    /// Zero.
    pub _reserved: u32,
}

impl PlantAxis {
    /// All zero.
    pub const ZERO: Self = Self {
        y_true_m: 0.0,
        u_applied_v: 0.0,
        latched: 0,
        _reserved: 0,
    };
}

/// The simulated plant's truth for one period, plant → recorders (a real rig has no such
/// frame; its recordings hold the measured position only).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantFrame {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// Axes in use, `1..=MAX_AXES`.
    pub axis_count: u32,
    /// The sample's `seq` (the sensor frame's).
    pub seq: u64,
    /// The sample's `t_sample_ns` \[ns\].
    pub t_sample_ns: u64,
    /// Axis slots; only the first `axis_count` are meaningful.
    pub axes: [PlantAxis; MAX_AXES],
}

impl PlantFrame {
    /// All zero except `layout_version`.
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            axis_count: 0,
            seq: 0,
            t_sample_ns: 0,
            axes: [PlantAxis::ZERO; MAX_AXES],
        }
    }
}

/// [`RecorderAck::seq`] before the recorder has received any journal frame.
pub const NO_JOURNAL: u64 = u64::MAX;

/// The recorder's acknowledgement, recorder → controller (latest value): how far it has
/// taken the journal, so a lockstep controller can wait for it and a timer-mode one can
/// tell whether it is keeping up.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderAck {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`RecorderState::Recording`] or [`RecorderState::Failed`] as `u32`.
    pub state: u32,
    /// `seq` of the newest journal frame taken from the queue; [`NO_JOURNAL`] before the first.
    pub seq: u64,
    /// The recorder's journal queue \[frames\]: a controller more than this far ahead of `seq`
    /// is overwriting frames.
    pub queue_frames: u64,
    /// Journal frames the recorder found missing (gaps in `seq`).
    pub gaps: u64,
    /// +1 per acknowledgement.
    pub ack_seq: u64,
    /// Publish instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_ack_ns: u64,
}

impl RecorderAck {
    /// A recorder that has taken nothing yet.
    pub const fn zeroed() -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            state: RecorderState::Recording as u32,
            seq: NO_JOURNAL,
            queue_frames: 0,
            gaps: 0,
            ack_seq: 0,
            t_ack_ns: 0,
        }
    }
}

const fn clamp_axes(axis_count: u32) -> usize {
    if axis_count as usize > MAX_AXES {
        MAX_AXES
    } else {
        axis_count as usize
    }
}

const fn well_formed(layout_version: u32, axis_count: u32) -> bool {
    layout_version == LAYOUT_VERSION && axis_count >= 1 && axis_count as usize <= MAX_AXES
}

/// A wire type: its iceoryx2 type name, which peers compare when they open a service. Any
/// change to a field bumps [`LAYOUT_VERSION`] and the name's `.vN` suffix.
pub trait WireType: Copy {
    /// The type name recorded for a service (`ehactl.<Type>.v<N>`).
    const TYPE_NAME: &'static str;
}

impl WireType for SensorAxis {
    const TYPE_NAME: &'static str = "ehactl.SensorAxis.v4";
}
impl WireType for SensorFrame {
    const TYPE_NAME: &'static str = "ehactl.SensorFrame.v4";
}
impl WireType for CommandAxis {
    const TYPE_NAME: &'static str = "ehactl.CommandAxis.v4";
}
impl WireType for CommandFrame {
    const TYPE_NAME: &'static str = "ehactl.CommandFrame.v4";
}
impl WireType for TelemetryAxis {
    const TYPE_NAME: &'static str = "ehactl.TelemetryAxis.v4";
}
impl WireType for TelemetryFrame {
    const TYPE_NAME: &'static str = "ehactl.TelemetryFrame.v4";
}
impl WireType for StatusAxis {
    const TYPE_NAME: &'static str = "ehactl.StatusAxis.v4";
}
impl WireType for StatusFrame {
    const TYPE_NAME: &'static str = "ehactl.StatusFrame.v4";
}
impl WireType for ControlFrame {
    const TYPE_NAME: &'static str = "ehactl.ControlFrame.v4";
}
impl WireType for ControlNote {
    const TYPE_NAME: &'static str = "ehactl.ControlNote.v4";
}
impl WireType for JournalFrame {
    const TYPE_NAME: &'static str = "ehactl.JournalFrame.v4";
}
impl WireType for PlantAxis {
    const TYPE_NAME: &'static str = "ehactl.PlantAxis.v4";
}
impl WireType for PlantFrame {
    const TYPE_NAME: &'static str = "ehactl.PlantFrame.v4";
}
impl WireType for RecorderAck {
    const TYPE_NAME: &'static str = "ehactl.RecorderAck.v4";
}

// No implicit padding: every type's size is the sum of its fields' sizes. A compile error
// here means a field change introduced padding; add an explicit `_reserved` field.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<SensorAxis>() == 3 * 8 + 2 * 4);
    assert!(size_of::<SensorFrame>() == 2 * 4 + 2 * 8 + MAX_AXES * size_of::<SensorAxis>());
    assert!(size_of::<CommandAxis>() == 8);
    assert!(size_of::<CommandFrame>() == 2 * 4 + 4 * 8 + 4 * 4 + MAX_AXES * 8);
    assert!(size_of::<TelemetryAxis>() == 21 * 8);
    assert!(
        size_of::<TelemetryFrame>()
            == 2 * 4 + 6 * 8 + 2 * 4 + MAX_AXES * size_of::<TelemetryAxis>()
    );
    assert!(size_of::<StatusAxis>() == 2 * 8 + 2 * 4);
    assert!(
        size_of::<StatusFrame>()
            == 4 * 4 + 16 * 8 + 9 * 8 + 2 * 4 + 3 * 8 + 2 * 4 + MAX_AXES * size_of::<StatusAxis>()
    );
    assert!(size_of::<ControlFrame>() == 2 * 4 + 2 * 8);
    assert!(size_of::<ControlNote>() == 2 * 4 + 2 * 8 + 2 * 4 + PARAM_WHO);
    assert!(
        size_of::<JournalFrame>()
            == 2 * 4
                + 4 * 8
                + 2 * 4
                + JOURNAL_REQUESTS * size_of::<ControlFrame>()
                + size_of::<SensorFrame>()
                + size_of::<CommandFrame>()
    );
    assert!(size_of::<PlantAxis>() == 2 * 8 + 2 * 4);
    assert!(size_of::<PlantFrame>() == 2 * 4 + 2 * 8 + MAX_AXES * size_of::<PlantAxis>());
    assert!(size_of::<RecorderAck>() == 2 * 4 + 5 * 8);
};

pub mod param;

pub use param::{
    PARAM_WHO, ParamLog, ParamOp, ParamRefusal, ParamReply, ParamRequest, ParamResponse,
    ParamSource,
};

#[cfg(test)]
mod tests;
