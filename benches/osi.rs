//! Decoding an ASAM OSI GroundTruth: the protobuf binary of the benchmark snapshot (four
//! obstacles and two road edges around the host, tests/fixtures/osi/four_obstacles_two_edges,
//! which also carries two painted lines, a stationary object without a base and fields
//! tdsteer skips), decoded with prost; decoded and mapped to the JSON snapshot; and its
//! protobuf JSON mapping through serde. Target: protobuf decode ≤ 10 µs (issue 14).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use prost::Message;
use tdsteer::service::osi::proto::GroundTruth;
use tdsteer::service::osi::{Encoding, OsiQuery, decode, to_request};

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/osi/four_obstacles_two_edges"
);

fn bench(c: &mut Criterion) {
    let binary = std::fs::read(format!("{FIXTURE}.osi.pb")).expect("the committed fixture");
    let json = std::fs::read(format!("{FIXTURE}.osi.json")).expect("the committed fixture");
    let gt = GroundTruth::decode(binary.as_slice()).expect("the fixture decodes");
    assert_eq!((gt.moving_object.len(), gt.lane_boundary.len()), (5, 4));
    let query = OsiQuery::default();
    let (request, _) = to_request(&gt, &query).expect("the fixture maps");
    assert_eq!((request.obstacles.len(), request.road_edges.len()), (4, 2));

    c.bench_function("osi/decode_protobuf", |b| {
        b.iter(|| GroundTruth::decode(black_box(binary.as_slice())))
    });
    c.bench_function("osi/decode_and_map_protobuf", |b| {
        b.iter(|| {
            let gt = decode(Encoding::Protobuf, black_box(&binary)).expect("decodes");
            to_request(&gt, &query).map(|(request, _)| request.obstacles.len())
        })
    });
    c.bench_function("osi/decode_json_mapping", |b| {
        b.iter(|| decode(Encoding::Json, black_box(&json)).map(|gt| gt.moving_object.len()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
