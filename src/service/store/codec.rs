//! The store's codec: how bodies and traces are compressed for storage, the same for every
//! backend.
//!
//! Evaluation bodies are raw deflate at the fast level (a third of the size for about 10 µs
//! per kilobyte, spent in the handlers rather than the writer). An evaluation row's bodies
//! (request, response and the original as received) are deflated together as one stream
//! ([`pack`]): one deflate state cleared a row instead of one a body, and the response and
//! the original find their repeats in the request. Rows stored before that keep a deflated
//! body a column and read back as they are ([`is_packed`] tells the two apart by the first
//! byte). Run traces are gzip'd CSV
//! ([`encode_trace`]): gzip carries a CRC-32 that catches a corrupt blob, and a blob copied
//! out of the database is a `.csv.gz` any tool reads.

use std::io::{Read, Write};

use flate2::read::{DeflateDecoder, GzDecoder};
use flate2::write::GzEncoder;
use flate2::{Compress, Compression, Decompress, FlushCompress, FlushDecompress, Status};

use super::StoreError;
use crate::model::scenario::Trace;

thread_local! {
    /// One compressor per thread, reset between bodies: creating a deflate state allocates
    /// and clears a few hundred kilobytes, which cost more than compressing a snapshot.
    static COMPRESSOR: std::cell::RefCell<Compress> =
        std::cell::RefCell::new(Compress::new(Compression::fast(), false));
}

thread_local! {
    /// The bodies of a [`pack`] joined, reused between rows.
    static SCRATCH: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Most bytes [`SCRATCH`] keeps between rows.
const SCRATCH_KEPT: usize = 1 << 16;

/// Raw-deflate `bytes` at the fast level.
pub fn compress(bytes: &[u8]) -> Vec<u8> {
    // Deflate never grows incompressible input by more than a few bytes per 16 KiB block.
    let mut out = Vec::with_capacity(bytes.len() + bytes.len() / 1000 + 64);
    deflate_into(bytes, &mut out);
    out
}

/// Raw-deflate `bytes` at the fast level, appended to `out`.
fn deflate_into(bytes: &[u8], out: &mut Vec<u8>) {
    COMPRESSOR.with(|cell| {
        let mut compressor = cell.borrow_mut();
        compressor.reset();
        out.reserve(bytes.len() + bytes.len() / 1000 + 64);
        loop {
            let consumed = usize::try_from(compressor.total_in()).unwrap_or(usize::MAX);
            let input = bytes.get(consumed..).unwrap_or_default();
            match compressor.compress_vec(input, out, FlushCompress::Finish) {
                Ok(Status::StreamEnd) => break,
                Ok(_) => out.reserve(out.capacity().max(64)),
                Err(e) => unreachable!("deflating from memory to memory cannot fail: {e}"),
            }
        }
    })
}

/// The first byte of a [`pack`]: a raw deflate stream never starts with it (bits 1–2, the
/// first block's type, are 3, which RFC 1951 §3.2.3 reserves as an error), so it tells a
/// pack from one deflated body.
const PACKED: u8 = 0xFE;
/// The pack's format version, its second byte.
const PACK_VERSION: u8 = 1;

/// A row's bodies, inflated from a [`pack`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Bodies {
    /// The request JSON.
    pub request: Vec<u8>,
    /// The response JSON.
    pub response: Vec<u8>,
    /// The body as received, when stored beside the request.
    pub original: Option<Vec<u8>>,
}

/// Whether `bytes` is a [`pack`] (rather than one [`compress`]ed body).
pub fn is_packed(bytes: &[u8]) -> bool {
    bytes.first() == Some(&PACKED)
}

fn push_varint(out: &mut Vec<u8>, mut n: u64) {
    while n >= 0x80 {
        out.push((n as u8) | 0x80);
        n >>= 7;
    }
    out.push(n as u8);
}

fn read_varint(bytes: &mut &[u8]) -> Option<u64> {
    let mut n = 0u64;
    for shift in (0..64).step_by(7) {
        let (&byte, rest) = bytes.split_first()?;
        *bytes = rest;
        n |= u64::from(byte & 0x7F) << shift;
        if byte < 0x80 {
            return Some(n);
        }
    }
    None
}

/// The three bodies of an evaluation row as one blob: [`PACKED`], [`PACK_VERSION`], the
/// lengths of the request, the response and the original plus one (0: none) as LEB128
/// varints, then one raw deflate stream (the fast level) of the three concatenated.
pub fn pack(request: &[u8], response: &[u8], original: Option<&[u8]>) -> Vec<u8> {
    let original_len = original.map_or(0, |o| o.len() as u64 + 1);
    let total = request.len() + response.len() + original.map_or(0, <[u8]>::len);
    SCRATCH.with(|scratch| {
        let mut joined = scratch.borrow_mut();
        joined.clear();
        joined.reserve(total);
        joined.extend_from_slice(request);
        joined.extend_from_slice(response);
        joined.extend_from_slice(original.unwrap_or_default());
        let mut out = Vec::with_capacity(total / 2 + 96);
        out.extend_from_slice(&[PACKED, PACK_VERSION]);
        push_varint(&mut out, request.len() as u64);
        push_varint(&mut out, response.len() as u64);
        push_varint(&mut out, original_len);
        deflate_into(&joined, &mut out);
        // A large body would keep its buffer for the thread's lifetime.
        if joined.capacity() > SCRATCH_KEPT {
            *joined = Vec::new();
        }
        out
    })
}

/// Inverse of [`pack`]; a blob that is not a whole pack is [`StoreError::Corrupt`].
pub fn unpack(bytes: &[u8]) -> Result<Bodies, StoreError> {
    let corrupt = |what: &str| StoreError::Corrupt(format!("a packed row's bodies: {what}"));
    let Some((&[PACKED, version], mut rest)) = bytes.split_first_chunk::<2>() else {
        return Err(corrupt("no pack header"));
    };
    if version != PACK_VERSION {
        return Err(corrupt(&format!("unknown version {version}")));
    }
    let mut length = || {
        read_varint(&mut rest)
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| corrupt("a bad length"))
    };
    let request_len = length()?;
    let response_len = length()?;
    let original_len = length()?;
    let total = request_len
        .checked_add(response_len)
        .and_then(|n| n.checked_add(original_len.saturating_sub(1)))
        .ok_or_else(|| corrupt("lengths overflow"))?;
    // Deflate expands at most 1032:1, so a corrupt length cannot reserve more than that.
    let mut joined = Vec::with_capacity(total.min(rest.len().saturating_mul(1032)));
    let mut inflater = Decompress::new(false);
    loop {
        let (read, written) = (inflater.total_in(), inflater.total_out());
        let input = usize::try_from(read)
            .ok()
            .and_then(|read| rest.get(read..))
            .unwrap_or_default();
        if joined.len() == joined.capacity() {
            joined.reserve(64);
        }
        let status = inflater
            .decompress_vec(input, &mut joined, FlushDecompress::None)
            .map_err(|e| corrupt(&format!("cannot inflate: {e}")))?;
        if joined.len() > total {
            return Err(corrupt(&format!(
                "more than the {total} bytes its lengths say"
            )));
        }
        match status {
            Status::StreamEnd => break,
            _ if (inflater.total_in(), inflater.total_out()) == (read, written) => {
                return Err(corrupt("the deflate stream is cut short"));
            }
            _ => {}
        }
    }
    if joined.len() != total {
        return Err(corrupt(&format!(
            "{} bytes inflated where the lengths say {total}",
            joined.len()
        )));
    }
    let original = original_len
        .checked_sub(1)
        .map(|_| joined.split_off(request_len + response_len));
    let response = joined.split_off(request_len);
    Ok(Bodies {
        request: joined,
        response,
        original,
    })
}

/// `value` as JSON, raw-deflated at the fast level as it is written: the JSON text never
/// exists whole (a 1,000,000-row fit's plot series, 5 MB deflated, took 13–17 MB off the
/// fit's peak this way). Read back by [`decompress`], as a body from [`compress`] is.
pub fn compress_json<T: serde::Serialize + ?Sized>(value: &T) -> serde_json::Result<Vec<u8>> {
    let encoder = flate2::write::DeflateEncoder::new(Vec::new(), Compression::fast());
    // serde_json writes a few bytes at a time; the deflater is fed in 64 KiB pieces.
    let mut writer = std::io::BufWriter::with_capacity(1 << 16, encoder);
    serde_json::to_writer(&mut writer, value)?;
    let encoder = writer
        .into_inner()
        .map_err(|e| serde_json::Error::io(e.into_error()))?;
    let mut out = encoder.finish().map_err(serde_json::Error::io)?;
    // The output grew by doubling: the spare capacity is up to its size again.
    out.shrink_to_fit();
    Ok(out)
}

/// Inverse of [`compress`].
pub fn decompress(bytes: &[u8]) -> Result<Vec<u8>, StoreError> {
    let mut out = Vec::with_capacity(bytes.len() * 3);
    DeflateDecoder::new(bytes)
        .read_to_end(&mut out)
        .map_err(|e| StoreError::Corrupt(format!("cannot inflate a body: {e}")))?;
    Ok(out)
}

/// Gzip the trace's CSV (default level: flate2's zlib-rs backend compresses the columns of
/// floats poorly at level 1).
pub fn encode_trace(trace: &Trace) -> Vec<u8> {
    let csv = trace.to_csv();
    let mut encoder = GzEncoder::new(Vec::with_capacity(csv.len() / 4), Compression::default());
    // Writing into a Vec cannot fail.
    encoder
        .write_all(csv.as_bytes())
        .expect("writing to a Vec cannot fail");
    encoder.finish().expect("writing to a Vec cannot fail")
}

/// Inflate a stored trace to its CSV text.
pub fn decode_trace_csv(gz: &[u8]) -> Result<String, String> {
    let mut text = String::new();
    GzDecoder::new(gz)
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot inflate a stored trace: {e}"))?;
    Ok(text)
}

/// `n` bytes of xorshift noise (incompressible), for the store's tests.
#[cfg(test)]
pub(crate) fn noise(n: usize, seed: u64) -> Vec<u8> {
    let mut state = seed | 1;
    (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as u8
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_deflated_as_written_inflates_to_the_json_text() {
        // Larger than the 64 KiB pieces the deflater is fed, with repeats to find.
        let value: Vec<(f64, String)> = (0..20_000)
            .map(|i| (f64::from(i) * 0.01, format!("row {}", i % 97)))
            .collect();
        let blob = compress_json(&value).expect("serialised");
        let text = serde_json::to_vec(&value).expect("serialised");
        assert!(
            blob.len() < text.len() / 3,
            "{} of {}",
            blob.len(),
            text.len()
        );
        assert_eq!(decompress(&blob).expect("inflated"), text);
        assert_eq!(
            decompress(&compress_json(&()).expect("serialised")).expect("inflated"),
            b"null"
        );
    }

    #[test]
    fn a_pack_gives_back_its_three_bodies() {
        let request = br#"{"time":1.5,"ego":{"position":{"x":0,"y":0}},"obstacles":[]}"#.repeat(9);
        let response = br#"{"id":"x","steering_angle":0.01,"objects":[]}"#.repeat(7);
        let (big, small) = (noise(70_000, 7), noise(1_000, 9));
        type Case<'a> = (&'a [u8], &'a [u8], Option<&'a [u8]>);
        let cases: [Case<'_>; 6] = [
            (&request, &response, None),
            (&request, &response, Some(&request)),
            (&request, &response, Some(b"")),
            (b"", b"", None),
            (b"", b"", Some(b"")),
            (b"{}", &big, Some(&small)),
        ];
        for (request, response, original) in cases {
            let packed = pack(request, response, original);
            assert!(is_packed(&packed));
            let bodies = unpack(&packed).expect("a whole pack");
            assert_eq!(bodies.request, request);
            assert_eq!(bodies.response, response);
            assert_eq!(bodies.original.as_deref(), original);
        }
        // One stream: the original that repeats the request costs a few bytes, not a third
        // of it again.
        let alone = pack(&request, &response, None).len();
        let with_copy = pack(&request, &response, Some(&request)).len();
        assert!(with_copy < alone + 16, "{with_copy} against {alone}");
        assert!(alone < (request.len() + response.len()) / 3);
    }

    #[test]
    fn a_deflated_body_is_never_taken_for_a_pack() {
        // The first block header of raw deflate has type 0, 1 or 2 in bits 1–2; 0xFE has 3.
        for (n, seed) in [(0, 1), (1, 2), (10, 3), (300, 4), (5_000, 5), (100_000, 6)] {
            let body = noise(n, seed);
            let deflated = compress(&body);
            assert!(!is_packed(&deflated));
            assert_eq!(decompress(&deflated).expect("deflate"), body);
            let text = b"{\"a\":1}".repeat(n / 7 + 1);
            assert!(!is_packed(&compress(&text)));
        }
        // And a pack is not a deflate stream: an older reader fails on it rather than
        // reading something else.
        assert!(decompress(&pack(b"{}", b"{}", None)).is_err());
    }

    #[test]
    fn a_broken_pack_is_corrupt_not_a_panic() {
        let packed = pack(b"{\"a\":1}", b"{\"b\":2}", Some(b"raw"));
        let corrupt = |bytes: &[u8]| matches!(unpack(bytes), Err(StoreError::Corrupt(_)));
        for cut in 0..packed.len() {
            assert!(corrupt(&packed[..cut]), "cut at {cut} of {}", packed.len());
        }
        let mut version = packed.clone();
        version[1] = 2;
        assert!(corrupt(&version));
        // Lengths that do not add up to what inflates.
        let mut lengths = packed.clone();
        lengths[2] += 1;
        assert!(corrupt(&lengths));
        // A length varint that never ends, and one beyond 64 bits.
        assert!(corrupt(&[PACKED, PACK_VERSION, 0xFF, 0xFF]));
        assert!(corrupt(
            &[&[PACKED, PACK_VERSION][..], &[0xFF; 12]].concat()
        ));
        assert!(corrupt(b""));
        assert!(corrupt(&compress(b"{}")));
    }

    #[test]
    fn varints_round_trip_at_their_boundaries() {
        for n in [
            0u64,
            1,
            127,
            128,
            16_383,
            16_384,
            u64::from(u32::MAX),
            u64::MAX,
        ] {
            let mut out = Vec::new();
            push_varint(&mut out, n);
            let mut rest = out.as_slice();
            assert_eq!(read_varint(&mut rest), Some(n));
            assert!(rest.is_empty());
        }
    }
}
