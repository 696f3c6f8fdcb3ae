//! The candump `-L` log the recorder writes, through the kernel: frames of the emulated
//! hardware (every message of a rig run, plus an error frame) become log lines with the
//! recorder's own writer (`rig_recorder::export::candump_line`), are read back
//! (`rig_recorder::candump::read_candump`) and played onto `RIG_VCAN` with the project's own
//! player (`rig_recorder::candump::play`) through the SocketCAN backend; a second socket
//! receives every frame identical to the original and `rig-protocol` decodes each to the same
//! values. Needs `RIG_VCAN` (tests/vcan/run); skips without it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_can::{CanBus, CanFrame};
use rig_config::RigConfig;
use rig_emu::{DriverScenario, Hardware};
use rig_recorder::candump::{frame_of, play, read_candump, record_of};
use rig_recorder::export::candump_line;
use rig_vcan_tests::{open, recv, vcan};

fn same_frame(a: &CanFrame, b: &CanFrame) -> bool {
    a.id() == b.id() && a.kind() == b.kind() && a.data() == b.data()
}

#[test]
fn a_candump_log_replays_onto_vcan_and_decodes_identically() {
    let Some((iface, _lock)) = vcan("a_candump_log_replays_onto_vcan_and_decodes_identically")
    else {
        return;
    };
    // 300 cycles of the emulated nodes: SteeringState, MotorState and GripForce at their
    // rates, heartbeats; and one controller error frame.
    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let mut hw = Hardware::new(&cfg, &DriverScenario::seed_default(&cfg)).unwrap();
    let mut frames: Vec<CanFrame> = Vec::new();
    for _ in 0..300 {
        let t = hw.time_ns();
        hw.tick(&mut |f| frames.push(f.with_timestamp(t)));
    }
    frames.push(
        CanFrame::error_frame(0x0000_0004, [0, 0x10, 0, 0, 0, 0, 0, 0]).with_timestamp(300_000_000),
    );
    assert!(frames.len() > 600, "{} frames", frames.len());

    let dir = std::env::temp_dir().join(format!("vcan-candump-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("can.log");
    let text: String = frames
        .iter()
        .map(|f| candump_line(&record_of(f), &iface) + "\n")
        .collect();
    std::fs::write(&log, text).unwrap();
    let entries = read_candump(&log).unwrap();
    assert_eq!(entries.len(), frames.len());
    for (e, f) in entries.iter().zip(&frames) {
        assert_eq!(e.iface, iface);
        let back = frame_of(&e.record).unwrap();
        assert!(same_frame(&back, f), "{back:?} vs {f:?}");
        assert_eq!(
            back.timestamp_ns / 1000,
            f.timestamp_ns / 1000,
            "µs timestamps"
        );
    }

    let mut rx = open(&iface);
    let mut tx = open(&iface);
    // Error frames reach a socket only with the error mask set; data frames always.
    let data: Vec<&CanFrame> = frames.iter().filter(|f| !f.is_error()).collect();
    let data_entries: Vec<_> = entries
        .iter()
        .filter(|e| !e.record.error)
        .cloned()
        .collect();
    // In chunks: a socket's receive buffer holds a few hundred CAN frames, and the player
    // sends unpaced.
    let mut sent = 0;
    for (chunk, want) in data_entries.chunks(50).zip(data.chunks(50)) {
        sent += play(chunk, &mut tx, false).unwrap();
        for want in want {
            let i = sent - chunk.len();
            let got = recv(&mut rx, &format!("frame {i}.. of the replayed log"));
            assert!(same_frame(&got, want), "{got:?} vs {want:?}");
            assert_eq!(
                rig_protocol::decode_any(got.id(), got.data()).ok(),
                rig_protocol::decode_any(want.id(), want.data()).ok(),
                "{want:?} decodes differently after the kernel"
            );
        }
    }
    assert_eq!(sent, data.len());
    assert!(
        matches!(rx.try_recv(), Ok(None)),
        "more frames than the log holds"
    );
    let _ = std::fs::remove_dir_all(dir);
}
