//! Per-request costs of `POST /v1/snapshots/evaluate` outside the model: parsing the body
//! (the plain pass every well-formed body takes, and the tracked passes a malformed one
//! falls back to) and compressing a body for storage. The body is the load benchmark's
//! snapshot (benches/load/evaluate.lua: four obstacles, two road edges). Also the stored
//! evaluation's time-ordered id.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::service::dto::EvaluateRequest;
use tdsteer::service::extract::{parse, parse_tracked};
use tdsteer::service::store::evaluations::compress;

/// The load benchmark's body, with its placeholders filled as `fixed_rate.sh` fills them.
fn body() -> Vec<u8> {
    let script = include_str!("load/evaluate.lua");
    let start = script.find("[[").map_or(0, |i| i + 2);
    let end = script[start..]
        .find("]]")
        .map_or(script.len(), |i| start + i);
    script[start..end]
        .replace("bench-%d", "bench-oha")
        .replace("\"time\":%d", "\"time\":1")
        .replace("\"store\":%s", "\"store\":true")
        .replace('\n', "")
        .into_bytes()
}

fn bench(c: &mut Criterion) {
    let body = body();
    assert!(
        parse::<EvaluateRequest>(&body).is_ok(),
        "the benchmark body parses"
    );
    c.bench_function("request/parse_plain", |b| {
        b.iter(|| parse::<EvaluateRequest>(black_box(&body)))
    });
    c.bench_function("request/parse_tracked", |b| {
        b.iter(|| parse_tracked::<EvaluateRequest>(black_box(&body)))
    });
    c.bench_function("request/compress_body", |b| {
        b.iter(|| compress(black_box(&body)))
    });
    c.bench_function("request/evaluation_id", |b| b.iter(uuid::Uuid::now_v7));
}

criterion_group!(benches, bench);
criterion_main!(benches);
