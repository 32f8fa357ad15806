//! The OI stream decoder (`StreamDecoder`) fed in chunks the input chooses, plus the Query List
//! reply splitter. Invariants: every frame handed out is a checked frame of known packets; the
//! frames' bytes plus the skipped bytes never exceed what was fed and miss at most one
//! buffered partial frame; and the chunking does not matter (same frames, same counters as
//! feeding everything at once).
//!
//! Input: byte 0 bit 0 = model (Create 1 / 2), bit 1 = decoder built with `expecting`;
//! byte 1 = number of expected ids (0–3), then those ids; then chunks, each a length byte
//! followed by that many stream bytes (the last chunk may be short).
#![no_main]

use libfuzzer_sys::fuzz_target;
use spfc_hal::oi::packet;
use spfc_hal::oi::stream::{Frame, MAX_FRAME};
use spfc_hal::oi::{Model, StreamDecoder};

fn decoder(model: Model, ids: Option<&[u8]>) -> Option<StreamDecoder> {
    match ids {
        Some(ids) => StreamDecoder::expecting(model, ids),
        None => Some(StreamDecoder::new(model)),
    }
}

fuzz_target!(|data: &[u8]| {
    let [flags, n_ids, rest @ ..] = data else {
        return;
    };
    let model = if flags & 1 == 0 {
        Model::Create1
    } else {
        Model::Create2
    };
    let n_ids = usize::from(n_ids % 4).min(rest.len());
    let (ids, mut rest) = rest.split_at(n_ids);
    let expect = (flags & 2 != 0).then_some(ids);

    // The Query List splitter on the same bytes (the driver's other decoder of robot bytes).
    let _ = packet::split_reply(ids, rest, model, |p| {
        let _ = (p.value(), packet::in_range(p, model));
    });

    let Some(mut chunked) = decoder(model, expect) else {
        return;
    };
    let mut whole = decoder(model, expect).expect("same arguments");

    let mut stream = Vec::new();
    let mut frames_chunked: Vec<Vec<u8>> = Vec::new();
    let mut good_bytes = 0u64;
    while let Some((&len, tail)) = rest.split_first() {
        let take = usize::from(len).min(tail.len());
        let (chunk, tail) = tail.split_at(take);
        rest = tail;
        stream.extend_from_slice(chunk);
        chunked.push(chunk, |f| {
            let checked = Frame::new_checked(f.as_bytes()).expect("handed-out frame checks");
            assert!(checked.check_packets(model).is_ok(), "known packets only");
            for p in f.packets(model) {
                assert_eq!(packet::single_size(p.id, model), Some(p.data.len()));
                let _ = (p.value(), packet::in_range(p, model));
            }
            if let Some(ids) = expect {
                assert!(f.packets(model).map(|p| p.id).eq(ids.iter().copied()));
            }
            good_bytes += f.total_len() as u64;
            frames_chunked.push(f.as_bytes().to_vec());
        });
        let c = chunked.counters();
        let fed = stream.len() as u64;
        let accounted = good_bytes + c.skipped;
        assert!(accounted <= fed, "accounted {accounted} > fed {fed}");
        assert!(
            fed - accounted < MAX_FRAME as u64,
            "more than a frame unaccounted"
        );
        assert_eq!(c.good as usize, frames_chunked.len());
        assert!(c.bad_checksum <= c.skipped);
    }

    let mut frames_whole: Vec<Vec<u8>> = Vec::new();
    whole.push(&stream, |f| frames_whole.push(f.as_bytes().to_vec()));
    assert_eq!(frames_whole, frames_chunked, "chunking changes the frames");
    assert_eq!(
        whole.counters(),
        chunked.counters(),
        "chunking changes the counters"
    );
});
