//! Round trips, refusals, and "decoding untrusted bytes never panics" (proptest).

use super::*;
use crate::task::Task;
use proptest::prelude::*;

const MAX: usize = 64 << 20;

pub(crate) fn push_grasp_transition(step: u32, compress: bool) -> Transition {
    let (h, w) = (16u16, 16u16);
    let n = h as usize * w as usize;
    let colour: Vec<u8> = (0..n * 3).map(|i| (i * 7 % 251) as u8).collect();
    let depth: Vec<f32> = (0..n).map(|i| (i % 13) as f32 * 0.004).collect();
    let obs = Observation::PushGrasp(HeightmapObs::pack(h, w, &colour, &depth, compress));
    Transition {
        task: Task::PushGrasp,
        episode: 3,
        step,
        obs: (step == 0).then(|| obs.clone()),
        action: Action::PushGrasp {
            primitive: Primitive::Grasp,
            rotation: 5,
            row: 10,
            col: 11,
        },
        reward: 1.0,
        next_obs: obs,
        done: false,
        truncated: false,
        change: true,
        success: true,
        initial_priority: 1.0,
        oldest_unacked: 0,
    }
}

fn pick_place_transition() -> Transition {
    let rgb = vec![9u8; 64 * 64 * 3];
    let state = vec![0.5f32; PICK_PLACE_STATE_DIM];
    let obs = Observation::PickPlace(ImageStateObs::pack(64, &rgb, &state, true));
    Transition {
        task: Task::PickPlace,
        episode: 0,
        step: 0,
        obs: Some(obs.clone()),
        action: Action::PickPlace {
            action: [0.1, -0.2, 0.3, 0.0, 0.0, 1.0, -1.0],
        },
        reward: -0.3,
        next_obs: obs,
        done: true,
        truncated: false,
        change: false,
        success: false,
        initial_priority: 2.0,
        oldest_unacked: 0,
    }
}

/// One valid encoded message of every kind, as seeds for mutation.
fn samples() -> Vec<Vec<u8>> {
    let t = push_grasp_transition(0, true);
    let stored = StoredTransition {
        obs: std::sync::Arc::new(t.next_obs.clone()),
        action: t.action.clone(),
        reward: 1.0,
        next_obs: std::sync::Arc::new(t.next_obs.clone()),
        done: false,
        truncated: false,
        change: true,
        success: false,
    };
    vec![
        encode("actor-0", 1, 2, &t),
        encode("actor-0", 1, 2, &pick_place_transition()),
        encode(
            "replay",
            0,
            0,
            &Ack {
                task: Task::PushGrasp,
                highest_seq: 9,
            },
        ),
        encode(
            "learner",
            0,
            0,
            &SampleRequest {
                task: Task::PickPlace,
                batch_size: 256,
            },
        ),
        encode(
            "replay",
            0,
            0,
            &SampleReply {
                status: SampleStatus::Ok,
                table_size: 3,
                beta: 0.4,
                items: vec![SampledItem {
                    key: 7,
                    probability: 0.25,
                    weight: 1.0,
                    behaviour_version: 3,
                    transition: stored,
                }],
            },
        ),
        encode(
            "learner",
            0,
            0,
            &PriorityUpdate {
                task: Task::PushGrasp,
                updates: vec![KeyPriority {
                    key: 1,
                    priority: 0.5,
                }],
            },
        ),
        encode(
            "learner",
            0,
            4,
            &WeightsAnnounce {
                task: Task::PushGrasp,
                version: 4,
                updates: 40,
                network: "compact".into(),
                weights: serde_bytes::ByteBuf::from(vec![1, 2, 3]),
            },
        ),
        encode(
            "learner",
            0,
            0,
            &Chunk {
                message_id: 1,
                index: 0,
                count: 2,
                total_len: 10,
                data: serde_bytes::ByteBuf::from(vec![0; 5]),
            },
        ),
    ]
}

/// Tries every decoder on `bytes`; none may panic.
fn decode_all(bytes: &[u8]) {
    let _ = decode::<Transition>(bytes, MAX);
    let _ = decode::<Ack>(bytes, MAX);
    let _ = decode::<SampleRequest>(bytes, MAX);
    let _ = decode::<SampleReply>(bytes, MAX);
    let _ = decode::<PriorityUpdate>(bytes, MAX);
    let _ = decode::<WeightsAnnounce>(bytes, MAX);
    let _ = decode::<Chunk>(bytes, MAX);
    let _ = decode::<StatsRequest>(bytes, MAX);
    let _ = decode::<StatsReply>(bytes, MAX);
    let _ = decode::<WeightsRequest>(bytes, MAX);
    if let Ok(Envelope { body, .. }) = decode::<Transition>(bytes, MAX) {
        for o in body.obs.iter().chain(std::iter::once(&body.next_obs)) {
            if let Observation::PushGrasp(h) = o {
                let _ = h.colour();
                let _ = h.depth_m();
            }
        }
    }
}

#[test]
fn round_trip_keeps_header_and_body() {
    for compress in [false, true] {
        let t = push_grasp_transition(0, compress);
        let bytes = encode("actor-1", 42, 7, &t);
        let env = decode::<Transition>(&bytes, MAX).unwrap();
        assert_eq!(env.header.sender, "actor-1");
        assert_eq!(env.header.seq, 42);
        assert_eq!(env.header.policy_version, 7);
        assert_eq!(env.header.kind, MessageKind::Transition);
        assert_eq!(env.body, t);
    }
}

#[test]
fn refusals_have_their_reasons() {
    let bytes = encode("actor-1", 1, 0, &push_grasp_transition(0, true));
    let reason = |r: Result<Envelope<Transition>, DecodeError>| r.unwrap_err().reason();
    assert_eq!(reason(decode(&bytes, 10)), "oversized");
    assert_eq!(
        decode::<Ack>(&bytes, MAX).unwrap_err().reason(),
        "wrong_kind"
    );
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert_eq!(reason(decode(&bad, MAX)), "bad_magic");
    let mut trailing = bytes.clone();
    trailing.push(0);
    assert_eq!(reason(decode(&trailing, MAX)), "trailing_bytes");
    assert_eq!(reason(decode(&bytes[..bytes.len() - 3], MAX)), "malformed");
    // Version: re-encode a header with another schema number.
    let mut hdr = decode_header(&bytes, MAX).unwrap();
    hdr.0.schema = SCHEMA_VERSION + 1;
    let mut other = bincode::serde::encode_to_vec(&hdr.0, bincode::config::standard()).unwrap();
    other.extend_from_slice(&bytes[hdr.1..]);
    assert_eq!(reason(decode(&other, MAX)), "bad_version");
    // Semantics: a later step without its observation is fine, step 0 without it is not.
    let mut t = push_grasp_transition(0, true);
    t.obs = None;
    assert_eq!(reason(decode(&encode("a", 1, 0, &t), MAX)), "invalid");
    let mut t = push_grasp_transition(0, true);
    t.initial_priority = f32::NAN;
    assert_eq!(reason(decode(&encode("a", 1, 0, &t), MAX)), "invalid");
    // A sender id that is not one key chunk.
    let t = push_grasp_transition(0, true);
    assert_eq!(reason(decode(&encode("a/b", 1, 0, &t), MAX)), "invalid");
}

#[test]
fn later_steps_do_not_carry_the_observation_again() {
    let first = encode("a", 1, 0, &push_grasp_transition(0, false)).len();
    let later = encode("a", 2, 0, &push_grasp_transition(1, false)).len();
    assert!(later * 2 < first + 64, "first {first} later {later}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, .. ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_all(&bytes);
    }

    #[test]
    fn random_bytes_behind_a_valid_header_never_panic(
        kind in 1u8..10, body in proptest::collection::vec(any::<u8>(), 0..512)
    ) {
        let mut bytes = encode("x", 0, 0, &Ack { task: Task::PushGrasp, highest_seq: 0 });
        // The header ends right before the Ack body (1 byte task + varint seq).
        bytes.truncate(bytes.len() - 2);
        let hdr_len = bytes.len();
        // Patch the kind byte: it follows magic (4) and the varint schema (1).
        bytes[5] = kind;
        bytes.extend_from_slice(&body);
        prop_assert!(bytes.len() >= hdr_len);
        decode_all(&bytes);
    }

    #[test]
    fn mutated_messages_never_panic(
        which in 0usize..8,
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        cut in any::<usize>(),
    ) {
        let mut bytes = samples()[which].clone();
        for (pos, val) in flips {
            let i = pos % bytes.len();
            bytes[i] = val;
        }
        decode_all(&bytes);
        let c = cut % (bytes.len() + 1);
        decode_all(&bytes[..c]);
    }
}

#[test]
fn a_header_claiming_a_huge_sender_is_refused_by_the_claim_limit() {
    let real = encode(
        "x",
        0,
        0,
        &Ack {
            task: Task::PushGrasp,
            highest_seq: 1,
        },
    );
    // magic (4) + schema (1) + kind (1), then a varint sender length of 1 GiB.
    let mut b = real[..6].to_vec();
    b.push(0xfd);
    b.extend_from_slice(&(1u64 << 30).to_le_bytes());
    b.extend_from_slice(b"abc");
    let err = decode::<Ack>(&b, usize::MAX).unwrap_err();
    // Refused by the limit before any allocation, not by running out of bytes.
    assert!(
        matches!(&err, DecodeError::MalformedHeader(m) if m.contains("Limit")),
        "{err:?}"
    );
}

#[test]
fn a_body_may_claim_only_a_bounded_multiple_of_its_length() {
    assert_eq!(claim_limit(10, usize::MAX), 4096);
    assert_eq!(claim_limit(1 << 20, usize::MAX), CLAIM_FACTOR << 20);
    assert_eq!(claim_limit(1 << 20, 1 << 10), CLAIM_FACTOR << 10);
    // Weights whose byte buffer claims 1 GiB in a few bytes.
    let real = encode(
        "learner.1",
        0,
        0,
        &WeightsAnnounce {
            task: Task::PushGrasp,
            version: 1,
            updates: 1,
            network: "n".into(),
            weights: vec![].into(),
        },
    );
    let mut b = real[..real.len() - 1].to_vec();
    b.push(0xfd); // u64 varint follows
    b.extend_from_slice(&(1u64 << 30).to_le_bytes());
    let err = decode::<WeightsAnnounce>(&b, usize::MAX).unwrap_err();
    assert!(
        matches!(&err, DecodeError::MalformedBody { message, .. } if message.contains("Limit")),
        "{err:?}"
    );
}

#[test]
fn an_lz4_blob_cannot_claim_more_than_lz4_can_expand() {
    let mut t = push_grasp_transition(1, true);
    let Observation::PushGrasp(h) = &mut t.next_obs else {
        unreachable!()
    };
    h.height = 4096;
    h.width = 4096;
    h.colour = Blob {
        codec: Codec::Lz4,
        raw_len: 4096 * 4096 * 3,
        data: vec![0].into(),
    };
    h.depth = Blob {
        codec: Codec::Lz4,
        raw_len: 4096 * 4096 * 2,
        data: vec![0].into(),
    };
    let err = decode::<Transition>(&encode("a", 1, 0, &t), MAX).unwrap_err();
    assert_eq!(err.reason(), "invalid", "{err}");
    let blob = Blob {
        codec: Codec::Lz4,
        raw_len: 1 << 30,
        data: vec![0; 4].into(),
    };
    assert!(blob.expand().is_err());
}
