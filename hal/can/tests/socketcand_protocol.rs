//! The socketcand element parser: the format socketcand writes, python-can's and SavvyCAN's
//! quirks, and garbage.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use proptest::prelude::*;
use rig_can::socketcand::protocol::{Decoder, Element, parse_element, parse_id};
use rig_can::{CanFrame, FrameKind};

fn send(text: &str) -> CanFrame {
    match parse_element(text) {
        Ok(Element::Send(f)) => f,
        other => panic!("{text}: {other:?}"),
    }
}

#[test]
fn handshake_elements() {
    for (t, e) in [
        ("< hi >", Element::Hi),
        ("< ok >", Element::Ok),
        ("< echo >", Element::Echo),
        ("< rawmode >", Element::RawMode),
        ("< open vcan0 >", Element::Open("vcan0".into())),
        ("<open can0>", Element::Open("can0".into())),
    ] {
        assert_eq!(parse_element(t), Ok(e.clone()), "{t}");
    }
    assert_eq!(Element::Open("vcan0".into()).to_string(), "< open vcan0 >");
    assert_eq!(
        parse_element("< error unknown command >"),
        Ok(Element::Error("unknown command".into()))
    );
    assert_eq!(
        parse_element("< statistics 1000 >"),
        Ok(Element::Command {
            name: "statistics".into(),
            args: "1000".into()
        })
    );
}

#[test]
fn send_as_socketcand_documents_it() {
    let f = send("< send 123 3 11 22 33 >");
    assert_eq!(f.to_string(), "123#112233");
    let f = send("< send 00000123 0 >");
    assert!(f.is_extended());
    assert_eq!(f.to_string(), "00000123#");
    // Formatting: 3/8 digit ids, decimal DLC, 2-digit bytes.
    assert_eq!(
        Element::Send(CanFrame::standard(0x12, &[0xA, 0xFF]).unwrap()).to_string(),
        "< send 012 2 0A FF >"
    );
}

#[test]
fn python_can_quirks_hex_dlc_and_unpadded_lowercase_bytes() {
    // python-can: f"< send {id:03X} {dlc:X} {' '.join(f'{x:x}')} >"
    let f = send("< send 123 8 0 1 a b ff 7f 10 9 >");
    assert_eq!(f.data(), &[0, 1, 0xA, 0xB, 0xFF, 0x7F, 0x10, 9]);
    let f = send("< send 7FF 0  >");
    assert_eq!(f.dlc(), 0);
    assert_eq!(f.raw_id(), 0x7FF);
    assert!(!f.is_extended());
    // Extended id with a small value, written with 8 digits.
    let f = send("< send 00000005 1 a >");
    assert!(f.is_extended() && f.raw_id() == 5);
}

#[test]
fn savvycan_quirks_bit31_and_large_ids_are_extended() {
    assert_eq!(parse_id("80000123"), Some((0x123, true)));
    assert_eq!(parse_id("800"), Some((0x800, true)), "> 0x7FF is extended");
    assert_eq!(parse_id("1ABCDEF"), Some((0x1AB_CDEF, true)));
    assert_eq!(parse_id("7ff"), Some((0x7FF, false)));
    assert_eq!(parse_id("5"), Some((5, false)));
    assert_eq!(parse_id("3FFFFFFF"), None, "beyond 29 bits");
    assert_eq!(parse_id(""), None);
    assert_eq!(parse_id("123456789"), None);
    assert_eq!(parse_id("12g"), None);
}

#[test]
fn frames_and_error_frames() {
    let e = parse_element("< frame 123 1700000000.123456 DEADBEEF >").unwrap();
    let Element::Frame(f) = e else {
        panic!("{e:?}")
    };
    assert_eq!(f.to_string(), "123#DEADBEEF");
    assert_eq!(f.timestamp_ns, 1_700_000_000_123_456_000);
    // Empty payload leaves two spaces.
    let e = parse_element("< frame 12345678 0.000001  >").unwrap();
    let Element::Frame(f) = e else {
        panic!("{e:?}")
    };
    assert!(f.is_extended() && f.dlc() == 0 && f.timestamp_ns == 1_000);
    let f = CanFrame::standard(0x7, &[])
        .unwrap()
        .with_timestamp(2_000_003_000);
    assert_eq!(Element::Frame(f).to_string(), "< frame 007 2.000003  >");

    let e = parse_element("< error 00000040 5.000000 >").unwrap();
    let Element::ErrorFrame(f) = e.clone() else {
        panic!("{e:?}")
    };
    assert_eq!(f.kind(), FrameKind::Error(0x40));
    assert_eq!(e.to_string(), "< error 00000040 5.000000 >");
}

#[test]
fn format_then_parse_round_trips() {
    for f in [
        CanFrame::standard(0, &[]).unwrap(),
        CanFrame::standard(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        CanFrame::data_frame(embedded_can::ExtendedId::new(0x1FFF_FFFF).unwrap(), &[9]).unwrap(),
        CanFrame::data_frame(embedded_can::ExtendedId::new(0x10).unwrap(), &[0xAB]).unwrap(),
    ] {
        let text = Element::Send(f).to_string();
        assert_eq!(parse_element(&text), Ok(Element::Send(f)), "{text}");
        let g = f.with_timestamp(123_456_789_000);
        let text = Element::Frame(g).to_string();
        assert_eq!(parse_element(&text), Ok(Element::Frame(g)), "{text}");
    }
}

#[test]
fn malformed_elements_are_errors_with_the_text() {
    for t in [
        "< send 123 9 0 0 0 0 0 0 0 0 0 >",
        "< send 123 2 1 >",
        "< send 123 1 100 >",
        "< send 123 1 zz >",
        "< send xyz 0 >",
        "< send >",
        "< frame 123 abc 00 >",
        "< frame 123 1.0 0 >",
        "< frame 123 1.0 001122334455667788 >",
        "< open >",
        "< open a b >",
        "<  >",
        "< hi",
        "hi >",
        "< h<i >",
        "< \u{1F600} >",
    ] {
        let e = parse_element(t).expect_err(t);
        assert!(!e.reason.is_empty());
        assert!(
            t.contains(e.text.trim()) || e.text.len() <= t.len(),
            "{t}: {e}"
        );
    }
}

#[test]
fn decoder_resyncs_after_garbage() {
    let mut d = Decoder::new();
    d.push(b"junk< hi >< frame 1 0.0 >\xff\xfe< ok ><<< echo >< rawmo");
    let mut out = Vec::new();
    while let Some(x) = d.next_element() {
        out.push(x);
    }
    assert!(out[0].is_err(), "junk");
    assert_eq!(out[1], Ok(Element::Hi));
    assert!(matches!(out[2], Ok(Element::Frame(_))));
    assert!(out[3].is_err(), "binary bytes");
    assert_eq!(out[4], Ok(Element::Ok));
    assert!(out.contains(&Ok(Element::Echo)));
    d.push(b"de >");
    assert_eq!(d.next_element(), Some(Ok(Element::RawMode)));
    // An unterminated element longer than the limit is dropped, not buffered forever.
    d.push(b"<");
    d.push(&[b'a'; 10_000]);
    assert!(matches!(d.next_element(), Some(Err(_))));
    d.push(b"< ok >");
    assert_eq!(d.next_element(), Some(Ok(Element::Ok)));
}

proptest! {
    #[test]
    fn parser_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse_element(&text);
        let mut d = Decoder::new();
        for chunk in bytes.chunks(7) {
            d.push(chunk);
            while d.next_element().is_some() {}
        }
    }

    #[test]
    fn protocolish_text_never_panics(s in "[<> a-zA-Z0-9.]{0,80}") {
        let _ = parse_element(&s);
        let mut d = Decoder::new();
        d.push(s.as_bytes());
        while d.next_element().is_some() {}
    }

    #[test]
    fn send_elements_round_trip(id in 0u32..0x2000_0000, ext in any::<bool>(),
                                data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let id = if ext { id } else { id & 0x7FF };
        let f = CanFrame::from_raw_parts(id, ext, FrameKind::Data, data.len() as u8,
            { let mut b = [0u8; 8]; b[..data.len()].copy_from_slice(&data); b }, 0).unwrap();
        prop_assert_eq!(parse_element(&Element::Send(f).to_string()), Ok(Element::Send(f)));
        // python-can's spelling of the same frame.
        let py = format!("< send {} {:X} {} >",
            if ext { format!("{id:08X}") } else { format!("{id:03X}") },
            data.len(),
            data.iter().map(|b| format!("{b:x}")).collect::<Vec<_>>().join(" "));
        prop_assert_eq!(parse_element(&py), Ok(Element::Send(f)));
    }
}
