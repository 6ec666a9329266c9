//! Property tests of the frame decoder: arbitrary bytes never panic, every frame the
//! decoder reports is counted, and a good frame after any garbage (and a delimiter)
//! always decodes.

use hil_gateway::wire::{decode_one, encode_vec, Decoder, Message, StateFrame};
use proptest::prelude::*;

fn state(seq: u16, x: f32) -> Message {
    Message::State(StateFrame {
        seq,
        dx_m: x,
        dy_m: -x,
        thd_rad: 0.5,
        vxd_mps: 0.0,
        vyd_mps: 1.5,
        wd_radps: 0.25,
        theta_rad: 0.4,
        flags: 0,
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic_and_every_frame_is_counted(
        bytes in proptest::collection::vec(any::<u8>(), 0..600),
        chunk in 1usize..80,
    ) {
        let mut d = Decoder::new();
        let (mut ok, mut bad) = (0u64, 0u64);
        for c in bytes.chunks(chunk) {
            d.feed(c, |r| if r.is_ok() { ok += 1 } else { bad += 1 });
        }
        prop_assert_eq!(d.stats.frames_ok, ok);
        prop_assert_eq!(d.stats.bad_frames(), bad);
        let _ = decode_one(&bytes);
    }

    #[test]
    fn a_good_frame_after_garbage_and_a_delimiter_decodes(
        garbage in proptest::collection::vec(any::<u8>(), 0..300),
        seq in any::<u16>(),
        x in -1e6f32..1e6,
    ) {
        let m = state(seq, x);
        let mut stream = garbage.clone();
        stream.push(0);
        stream.extend_from_slice(&encode_vec(&m));
        let mut d = Decoder::new();
        let mut last = None;
        d.feed(&stream, |r| last = Some(r));
        prop_assert_eq!(last, Some(Ok(m)));
    }

    #[test]
    fn encode_decode_round_trips(seq in any::<u16>(), x in any::<f32>()) {
        let m = state(seq, x);
        let f = encode_vec(&m);
        prop_assert!(f.len() <= hil_gateway::wire::MAX_FRAME_BYTES);
        let got = decode_one(&f);
        // NaN != NaN: compare the encodings instead
        prop_assert_eq!(got.map(|g| encode_vec(&g)), Ok(f));
    }
}
