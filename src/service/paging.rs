//! Paging of the listings: the `page_size` and `page_token` query parameters, each listing's
//! page-size limits and its token encoding, in one place.
//!
//! A listing is named by its token type ([`PageToken`]), which fixes the limits and how a
//! position in the listing is written as an opaque token. The formats differ between
//! listings (decimal, `j` or `r` and 16 hex digits, 32 hex digits), so a token of one listing
//! is refused by the others.

use super::error::FieldError;
use super::store::Cursor;

/// Detail of a `page_token` this listing did not issue.
const NOT_OUR_TOKEN: &str = "not a token of this listing";

/// A position in one listing, written as an opaque `page_token`.
pub trait PageToken: Sized {
    /// Page size when `page_size` is absent.
    const DEFAULT_SIZE: u32;
    /// Largest accepted `page_size`.
    const MAX_SIZE: u32;
    /// A regular expression (ECMA 262, as OpenAPI reads it) that every token this listing
    /// issues matches and that [`PageToken::decode`] accepts whole: the document's
    /// `page_token` schema, so a client that generates tokens from it is never refused.
    const PATTERN: &'static str;
    /// The token of this position.
    fn encode(&self) -> String;
    /// The position of a token made by [`PageToken::encode`]; `None` for anything else.
    fn decode(token: &str) -> Option<Self>;
}

/// A validated page request of the listing `T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paging<T> {
    /// Rows on the page, 1 to `T::MAX_SIZE`.
    pub size: u32,
    /// Where the page starts: after this position; `None` for the first page.
    pub after: Option<T>,
}

impl<T: PageToken> Paging<T> {
    /// Parse `page_size` and `page_token` as received in the query string. Each invalid one
    /// is added to `errors` (at `/page_size` or `/page_token`, answered 422 with the other
    /// parameters' errors) and replaced by its default.
    pub fn parse(
        page_size: Option<&str>,
        page_token: Option<&str>,
        errors: &mut Vec<FieldError>,
    ) -> Self {
        let size = match page_size.map(str::parse::<u32>) {
            None => T::DEFAULT_SIZE,
            Some(Ok(n)) if (1..=T::MAX_SIZE).contains(&n) => n,
            Some(_) => {
                errors.push(FieldError::new(
                    "/page_size",
                    format!("must be an integer from 1 to {}", T::MAX_SIZE),
                ));
                T::DEFAULT_SIZE
            }
        };
        let after = page_token.and_then(|token| {
            let after = T::decode(token);
            if after.is_none() {
                errors.push(FieldError::new("/page_token", NOT_OUR_TOKEN));
            }
            after
        });
        Self { size, after }
    }

    /// Rows to fetch: one more than the page, which tells whether another page follows.
    pub fn fetch(&self) -> u32 {
        // size ≤ MAX_SIZE, far below u32::MAX.
        self.size + 1
    }

    /// Cut `rows` (at most [`Paging::fetch`] of them) to the page and return the next page's
    /// token, the position of the last row kept, when more rows follow.
    pub fn finish<R>(&self, rows: &mut Vec<R>, position: impl Fn(&R) -> T) -> Option<String> {
        let size = self.size as usize;
        if rows.len() > size {
            rows.truncate(size);
            rows.last().map(|row| position(row).encode())
        } else {
            None
        }
    }
}

/// Session evaluations (`/v1/sessions/{session}/evaluations`), in time order: 100 by
/// default, at most 1000; the token is the time's bits and the sequence number, 16 hex
/// digits each.
impl PageToken for Cursor {
    const DEFAULT_SIZE: u32 = 100;
    const MAX_SIZE: u32 = 1000;
    // The time's bits with an exponent that is not all ones (no NaN, no infinity), then a
    // sequence number below 2^63.
    const PATTERN: &'static str =
        "^(?:[0-9a-f]{2}[0-9a-e]|[0-9a-f][0-9a-e]f|[0-689a-e]ff)[0-9a-f]{13}[0-7][0-9a-f]{15}$";

    fn encode(&self) -> String {
        format!("{:016x}{:016x}", self.time.to_bits(), self.seq)
    }

    fn decode(token: &str) -> Option<Self> {
        if token.len() != 32 || !token.is_ascii() {
            return None;
        }
        let time = f64::from_bits(u64::from_str_radix(&token[..16], 16).ok()?);
        let seq = i64::from_str_radix(&token[16..], 16).ok()?;
        (!time.is_nan() && seq >= 0).then_some(Self { time, seq })
    }
}

/// Driver profiles (`/v1/drivers`), in creation order: 50 by default, at most 500; the
/// token is the last profile's sequence number in decimal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriverToken(pub i64);

impl PageToken for DriverToken {
    const DEFAULT_SIZE: u32 = 50;
    const MAX_SIZE: u32 = 500;
    const PATTERN: &'static str = "^[0-9]{1,18}$";

    fn encode(&self) -> String {
        self.0.to_string()
    }

    fn decode(token: &str) -> Option<Self> {
        token.parse().ok().filter(|n| *n >= 0).map(Self)
    }
}

/// `prefix` and 16 hex digits of a non-negative `n`.
fn prefixed(prefix: char, n: i64) -> String {
    format!("{prefix}{n:016x}")
}

fn unprefixed(prefix: char, token: &str) -> Option<i64> {
    token
        .strip_prefix(prefix)
        .filter(|hex| hex.len() == 16)
        .and_then(|hex| i64::from_str_radix(hex, 16).ok())
        .filter(|n| *n >= 0)
}

/// Jobs (`/v1/jobs`), newest first: 50 by default, at most 1000; the token is `j` and the
/// last job's cursor in 16 hex digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JobToken(pub i64);

impl PageToken for JobToken {
    const DEFAULT_SIZE: u32 = 50;
    const MAX_SIZE: u32 = 1000;
    const PATTERN: &'static str = "^j[0-7][0-9a-f]{15}$";

    fn encode(&self) -> String {
        prefixed('j', self.0)
    }

    fn decode(token: &str) -> Option<Self> {
        unprefixed('j', token).map(Self)
    }
}

/// A job's runs (`/v1/jobs/{id}/runs`), by index: 50 by default, at most 1000; the token is
/// `r` and the last run's index in 16 hex digits (an index past `u32` reads as the last).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunToken(pub u32);

impl PageToken for RunToken {
    const DEFAULT_SIZE: u32 = 50;
    const MAX_SIZE: u32 = 1000;
    const PATTERN: &'static str = "^r[0-7][0-9a-f]{15}$";

    fn encode(&self) -> String {
        prefixed('r', i64::from(self.0))
    }

    fn decode(token: &str) -> Option<Self> {
        unprefixed('r', token).map(|n| Self(u32::try_from(n).unwrap_or(u32::MAX)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse<T: PageToken>(size: Option<&str>, token: Option<&str>) -> (Paging<T>, Vec<String>) {
        let mut errors = Vec::new();
        let paging = Paging::<T>::parse(size, token, &mut errors);
        (paging, errors.into_iter().map(|e| e.pointer).collect())
    }

    #[test]
    fn sizes_default_bound_and_name_the_parameter() {
        let (p, e) = parse::<DriverToken>(None, None);
        assert_eq!((p.size, p.after, e.len()), (50, None, 0));
        assert_eq!(parse::<Cursor>(None, None).0.size, 100);
        assert_eq!(parse::<JobToken>(Some("1000"), None).0.size, 1000);
        assert_eq!(parse::<DriverToken>(Some("500"), None).0.size, 500);
        for bad in ["0", "501", "-1", "ten", "", "1.5"] {
            let (p, e) = parse::<DriverToken>(Some(bad), None);
            assert_eq!((p.size, e), (50, vec!["/page_size".to_owned()]), "{bad:?}");
        }
        let (_, e) = parse::<RunToken>(Some("0"), Some("zzz"));
        assert_eq!(e, ["/page_size", "/page_token"]);
    }

    /// Every token a listing issues matches its documented pattern, and every string the
    /// pattern admits (drawn from the pattern's alphabet, kept when it matches) decodes.
    fn pattern_is_what_decode_accepts<T: PageToken>(issued: &[String], alphabet: &[u8]) {
        let re = regex_automata::meta::Regex::new(T::PATTERN).expect("a valid pattern");
        for token in issued {
            assert!(re.is_match(token), "{token} does not match {}", T::PATTERN);
            assert!(T::decode(token).is_some(), "{token}");
        }
        // A fixed linear congruential sequence: the same strings on every run.
        let mut state: u64 = 0x2545_f491_4f6c_dd1d;
        let mut matched = 0;
        for _ in 0..20_000 {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let len = issued[0].len();
            let token: String = (0..len)
                .map(|i| {
                    let r = (state.rotate_left(7 * i as u32) >> 33) as usize;
                    char::from(alphabet[r % alphabet.len()])
                })
                .collect();
            if re.is_match(&token) {
                matched += 1;
                assert!(
                    T::decode(&token).is_some(),
                    "{token} matches but is refused"
                );
            }
        }
        assert!(
            matched > 100,
            "only {matched} strings matched {}",
            T::PATTERN
        );
    }

    #[test]
    fn the_documented_token_patterns_are_what_the_listings_accept() {
        let hex = b"0123456789abcdef";
        let cursors: Vec<String> = [(0.0, 0), (-2.5, 41), (1.0e9, i64::MAX), (f64::MIN, 3)]
            .into_iter()
            .map(|(time, seq)| Cursor { time, seq }.encode())
            .collect();
        pattern_is_what_decode_accepts::<Cursor>(&cursors, hex);
        let drivers: Vec<String> = ["123456789012345678", "0", "7"]
            .into_iter()
            .map(str::to_owned)
            .collect();
        pattern_is_what_decode_accepts::<DriverToken>(&drivers, b"0123456789");
        let jobs: Vec<String> = [0, 7, i64::MAX]
            .into_iter()
            .map(|n| JobToken(n).encode())
            .collect();
        pattern_is_what_decode_accepts::<JobToken>(&jobs, b"j0123456789abcdef");
        let runs: Vec<String> = [0, 7, u32::MAX]
            .into_iter()
            .map(|n| RunToken(n).encode())
            .collect();
        pattern_is_what_decode_accepts::<RunToken>(&runs, b"r0123456789abcdef");
    }

    #[test]
    fn tokens_round_trip_and_are_refused_by_other_listings() {
        let cursor = Cursor {
            time: -2.5,
            seq: 41,
        };
        let tokens = [
            cursor.encode(),
            DriverToken(7).encode(),
            JobToken(7).encode(),
            RunToken(7).encode(),
        ];
        for c in [
            cursor,
            Cursor {
                time: f64::INFINITY,
                seq: 1 << 40,
            },
        ] {
            assert_eq!(Cursor::decode(&c.encode()), Some(c));
        }
        assert_eq!(tokens[1], "7");
        assert_eq!(tokens[2], "j0000000000000007");
        assert_eq!(tokens[3], "r0000000000000007");
        assert_eq!(DriverToken::decode(&tokens[1]), Some(DriverToken(7)));
        assert_eq!(JobToken::decode(&tokens[2]), Some(JobToken(7)));
        assert_eq!(RunToken::decode(&tokens[3]), Some(RunToken(7)));
        for (i, token) in tokens.iter().enumerate() {
            assert_eq!(Cursor::decode(token).is_some(), i == 0, "{token}");
            assert_eq!(DriverToken::decode(token).is_some(), i == 1, "{token}");
            assert_eq!(JobToken::decode(token).is_some(), i == 2, "{token}");
            assert_eq!(RunToken::decode(token).is_some(), i == 3, "{token}");
        }
        assert_eq!(DriverToken::decode("-1"), None);
        assert_eq!(JobToken::decode("j8000000000000000"), None);
        assert_eq!(
            RunToken::decode("r0000000100000000"),
            Some(RunToken(u32::MAX))
        );
        let nan = format!("{:016x}{:016x}", f64::NAN.to_bits(), 1);
        assert_eq!(Cursor::decode(&nan), None);
        assert_eq!(Cursor::decode(&"z".repeat(32)), None);
    }

    #[test]
    fn finish_cuts_the_extra_row_and_tokens_the_last_kept() {
        let paging = Paging::<DriverToken> {
            size: 2,
            after: None,
        };
        assert_eq!(paging.fetch(), 3);
        let mut rows = vec![10_i64, 11, 12];
        assert_eq!(
            paging.finish(&mut rows, |r| DriverToken(*r)),
            Some("11".into())
        );
        assert_eq!(rows, [10, 11]);
        let mut last = vec![12_i64, 13];
        assert_eq!(paging.finish(&mut last, |r| DriverToken(*r)), None);
        assert_eq!(last, [12, 13]);
    }
}
