//! The store's codec: how bodies and traces are compressed for storage, the same for every
//! backend.
//!
//! Evaluation bodies are raw deflate at the fast level (a third of the size for about 10 µs
//! per kilobyte, spent in the handlers rather than the writer). Run traces are gzip'd CSV
//! ([`encode_trace`]): gzip carries a CRC-32 that catches a corrupt blob, and a blob copied
//! out of the database is a `.csv.gz` any tool reads.

use std::io::{Read, Write};

use flate2::read::{DeflateDecoder, GzDecoder};
use flate2::write::GzEncoder;
use flate2::{Compress, Compression, FlushCompress, Status};

use super::StoreError;
use crate::model::scenario::Trace;

thread_local! {
    /// One compressor per thread, reset between bodies: creating a deflate state allocates
    /// and clears a few hundred kilobytes, which cost more than compressing a snapshot.
    static COMPRESSOR: std::cell::RefCell<Compress> =
        std::cell::RefCell::new(Compress::new(Compression::fast(), false));
}

/// Raw-deflate `bytes` at the fast level.
pub fn compress(bytes: &[u8]) -> Vec<u8> {
    COMPRESSOR.with(|cell| {
        let mut compressor = cell.borrow_mut();
        compressor.reset();
        // Deflate never grows incompressible input by more than a few bytes per 16 KiB block.
        let mut out = Vec::with_capacity(bytes.len() + bytes.len() / 1000 + 64);
        loop {
            let consumed = usize::try_from(compressor.total_in()).unwrap_or(usize::MAX);
            let input = bytes.get(consumed..).unwrap_or_default();
            match compressor.compress_vec(input, &mut out, FlushCompress::Finish) {
                Ok(Status::StreamEnd) => break,
                Ok(_) => out.reserve(out.capacity().max(64)),
                Err(e) => unreachable!("deflating from memory to memory cannot fail: {e}"),
            }
        }
        out
    })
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
