//! Access control: API keys with `read` and `write` scopes, and the `Host` and `Origin`
//! checks that every request passes, keys or not.
//!
//! # Keys
//!
//! A key is `tdsk_` followed by 64 hexadecimal digits (256 random bits). The service never
//! stores a key, only the SHA-256 of it: the keys file (`--api-keys-file`) and the
//! `TDSTEER_API_KEYS` variable hold lines `<scope> <sha256-hex> [label]` (`#` starts a
//! comment; in the variable `;` also separates lines). `tdsteer keys new --scope write`
//! prints a new key and the line that admits it. A client sends `Authorization: Bearer
//! <key>`. `GET` and `HEAD` need `read`, everything else `write`; the WebSocket stream,
//! which evaluates and stores, needs `write`. A `write` key may also read.
//!
//! `/healthz`, `/readyz`, `/openapi.json` and `/docs` are open; everything else, `/metrics`
//! included, needs a key once keys are configured. Without keys nothing needs one, which
//! `serve` allows only on a loopback address unless `--insecure-no-auth` is given.
//!
//! # Host and Origin
//!
//! A request whose `Host` is not an allowed host name (by default the loopback names and
//! the `--addr` host) is refused with 421: a page on another site that has its name resolve
//! to this service (DNS rebinding) sends its own name. A request with an `Origin` header
//! that is not the origin the request addresses (same host and port), nor one of
//! `--allowed-origins`, is refused with 403: that is a foreign page's form post, fetch or
//! WebSocket. Clients other than browsers send no `Origin` and are not affected. The probes
//! skip the `Host` check (orchestrators probe by pod address).

use std::fmt::Write as _;
use std::net::{IpAddr, SocketAddr};

use anyhow::{Context, bail};
use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use super::config::Config;
use super::error::ApiError;
use super::state::AppState;

/// The prefix of every key `tdsteer keys new` makes.
pub const KEY_PREFIX: &str = "tdsk_";

/// What a key may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum Scope {
    /// `GET` and `HEAD`.
    Read,
    /// Everything; includes `read`.
    Write,
}

impl Scope {
    fn name(self) -> &'static str {
        match self {
            Self::Read => "read",
            Self::Write => "write",
        }
    }
}

/// One admitted key: the SHA-256 of the key, its scope and a label for the logs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyEntry {
    /// SHA-256 of the key's text.
    pub hash: [u8; 32],
    /// What it may do.
    pub scope: Scope,
    /// Free text after the hash (`""` when none).
    pub label: String,
}

/// The SHA-256 of `key` as 64 lowercase hexadecimal digits.
pub fn hash_hex(key: &str) -> String {
    hex(&Sha256::digest(key.as_bytes()))
}

fn hex(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        // Writing to a String cannot fail.
        let _ = write!(out, "{b:02x}");
    }
    out
}

fn unhex(text: &str) -> Option<[u8; 32]> {
    if text.len() != 64 || !text.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, slot) in out.iter_mut().enumerate() {
        *slot = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// 32 bytes from `/dev/urandom`; where that cannot be read, two v4 UUIDs (uuid's
/// generator, seeded by the operating system: 244 random bits).
fn random_bytes() -> [u8; 32] {
    let mut out = [0u8; 32];
    #[cfg(unix)]
    {
        use std::io::Read as _;
        if let Ok(mut f) = std::fs::File::open("/dev/urandom")
            && f.read_exact(&mut out).is_ok()
        {
            return out;
        }
    }
    out[..16].copy_from_slice(uuid::Uuid::new_v4().as_bytes());
    out[16..].copy_from_slice(uuid::Uuid::new_v4().as_bytes());
    out
}

/// A new random key and the keys-file line that admits it with `scope`.
pub fn new_key(scope: Scope, label: &str) -> (String, String) {
    let key = format!("{KEY_PREFIX}{}", hex(&random_bytes()));
    let mut line = format!("{} {}", scope.name(), hash_hex(&key));
    let label = label.trim();
    if !label.is_empty() {
        line.push(' ');
        line.push_str(label);
    }
    (key, line)
}

/// Parse keys-file text: one `<scope> <sha256-hex> [label]` per line (`;` also ends a
/// line), `#` comments, blank lines ignored. `source` names the text in errors.
pub fn parse_keys(text: &str, source: &str) -> anyhow::Result<Vec<KeyEntry>> {
    let mut keys = Vec::new();
    for (n, raw) in text.split(['\n', ';']).enumerate() {
        let line = raw.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let mut words = line.splitn(3, char::is_whitespace);
        let scope = match words.next() {
            Some("read") => Scope::Read,
            Some("write") => Scope::Write,
            other => bail!(
                "{source}, entry {}: the scope must be `read` or `write`, found {:?}",
                n + 1,
                other.unwrap_or_default()
            ),
        };
        let hash_text = words.next().unwrap_or_default().trim();
        let Some(hash) = unhex(&hash_text.to_ascii_lowercase()) else {
            bail!(
                "{source}, entry {}: expected the key's SHA-256 as 64 hexadecimal digits \
                 (`tdsteer keys new` prints the line), found {hash_text:?}",
                n + 1
            );
        };
        let label = words.next().unwrap_or_default().trim().to_owned();
        keys.push(KeyEntry { hash, scope, label });
    }
    Ok(keys)
}

/// The access rules of a running service.
#[derive(Debug, Clone, Default)]
pub struct Access {
    /// Admitted keys; empty: no key needed.
    pub keys: Vec<KeyEntry>,
    /// Allowed `Host` names, lowercase, without port or brackets; `None`: any.
    pub allowed_hosts: Option<Vec<String>>,
    /// Origins allowed besides the request's own (`https://app.example:8443`), lowercase.
    pub allowed_origins: Vec<String>,
}

impl Access {
    /// The rules of `config`: keys from the file and the variable, allowed hosts from the
    /// flag or else the loopback names and the `--addr` host.
    pub fn from_config(config: &Config) -> anyhow::Result<Self> {
        let mut keys = Vec::new();
        if let Some(path) = &config.api_keys_file {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the API keys file {}", path.display()))?;
            keys.extend(parse_keys(&text, &path.display().to_string())?);
        }
        if let Some(text) = &config.api_keys {
            keys.extend(parse_keys(text, "TDSTEER_API_KEYS")?);
        }
        let allowed_hosts = if config.allowed_hosts.iter().any(|h| h.trim() == "*") {
            None
        } else if config.allowed_hosts.is_empty() {
            Some(default_hosts(config.addr))
        } else {
            Some(
                config
                    .allowed_hosts
                    .iter()
                    .map(|h| normalize_host(h.trim()))
                    .filter(|h| !h.is_empty())
                    .collect(),
            )
        };
        let allowed_origins = config
            .allowed_origins
            .iter()
            .map(|o| o.trim().trim_end_matches('/').to_ascii_lowercase())
            .filter(|o| !o.is_empty())
            .collect();
        Ok(Self {
            keys,
            allowed_hosts,
            allowed_origins,
        })
    }

    /// Whether requests need a key.
    pub fn requires_keys(&self) -> bool {
        !self.keys.is_empty()
    }

    /// Refuse a `Host` that is not allowed (421) or missing (400).
    pub fn check_host(&self, headers: &HeaderMap, uri: &axum::http::Uri) -> Result<(), ApiError> {
        let Some(allowed) = &self.allowed_hosts else {
            return Ok(());
        };
        let Some(host) = request_host(headers, uri) else {
            return Err(ApiError::MisdirectedRequest(
                "the request has no Host header".to_owned(),
            ));
        };
        let name = normalize_host(&host);
        if allowed.contains(&name) {
            Ok(())
        } else {
            Err(ApiError::MisdirectedRequest(format!(
                "the host {name:?} is not one this service answers for (--allowed-hosts)"
            )))
        }
    }

    /// Refuse an `Origin` that is neither the request's own nor an allowed one (403).
    pub fn check_origin(&self, headers: &HeaderMap, uri: &axum::http::Uri) -> Result<(), ApiError> {
        let Some(origin) = headers.get(header::ORIGIN) else {
            return Ok(());
        };
        let origin = origin
            .to_str()
            .unwrap_or_default()
            .trim()
            .trim_end_matches('/')
            .to_ascii_lowercase();
        if self.allowed_origins.contains(&origin) {
            return Ok(());
        }
        let own = request_host(headers, uri).map(|h| h.to_ascii_lowercase());
        if let (Some(own), Some(authority)) = (own, origin_authority(&origin))
            && same_authority(&own, &authority)
        {
            return Ok(());
        }
        Err(ApiError::Forbidden(format!(
            "requests from the origin {origin:?} are not allowed (--allowed-origins)"
        )))
    }

    /// The key of the request, if it needs one for `method path`: 401 when missing or
    /// unknown, 403 when its scope is too small.
    pub fn authorize(
        &self,
        method: &Method,
        path: &str,
        headers: &HeaderMap,
    ) -> Result<(), ApiError> {
        if !self.requires_keys() || is_open(path) {
            return Ok(());
        }
        let Some(presented) = bearer(headers) else {
            return Err(ApiError::Unauthorized(
                "this service needs an API key: send `Authorization: Bearer <key>`".to_owned(),
            ));
        };
        let hash: [u8; 32] = Sha256::digest(presented.as_bytes()).into();
        let Some(entry) = self.keys.iter().find(|k| k.hash == hash) else {
            return Err(ApiError::Unauthorized(
                "the API key is not known".to_owned(),
            ));
        };
        let needed = required_scope(method, path);
        if entry.scope >= needed {
            Ok(())
        } else {
            Err(ApiError::Forbidden(format!(
                "{method} {path} needs a key with the `{}` scope; this key has `{}`",
                needed.name(),
                entry.scope.name()
            )))
        }
    }
}

/// Paths open to everyone: the probes, the OpenAPI document and the docs UI.
pub fn is_open(path: &str) -> bool {
    is_probe(path)
        || path == super::openapi::OPENAPI_PATH
        || path == super::openapi::DOCS_PATH
        || path.starts_with("/docs/")
}

/// The liveness and readiness probes (no `Host` check either).
pub fn is_probe(path: &str) -> bool {
    path == "/healthz" || path == "/readyz"
}

/// The scope `method path` needs: `read` for `GET`/`HEAD`, `write` otherwise and for the
/// WebSocket stream (it evaluates and stores).
pub fn required_scope(method: &Method, path: &str) -> Scope {
    let stream = path.starts_with("/v1/sessions/") && path.ends_with("/stream");
    if !stream && (method == Method::GET || method == Method::HEAD) {
        Scope::Read
    } else {
        Scope::Write
    }
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    let value = headers.get(header::AUTHORIZATION)?.to_str().ok()?.trim();
    let (scheme, token) = value.split_once(' ')?;
    scheme
        .eq_ignore_ascii_case("bearer")
        .then_some(token.trim())
        .filter(|t| !t.is_empty())
}

/// `Host`, or the URI's authority (HTTP/2 has `:authority`, no `Host`).
fn request_host(headers: &HeaderMap, uri: &axum::http::Uri) -> Option<String> {
    headers
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .map(str::to_owned)
        .or_else(|| uri.authority().map(|a| a.as_str().to_owned()))
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
}

/// A host without its port and IPv6 brackets, lowercase: `[::1]:80` → `::1`.
pub fn normalize_host(host: &str) -> String {
    let host = host.trim().to_ascii_lowercase();
    if let Some(rest) = host.strip_prefix('[') {
        return rest.split(']').next().unwrap_or_default().to_owned();
    }
    match host.rsplit_once(':') {
        Some((name, port)) if !name.contains(':') && port.bytes().all(|b| b.is_ascii_digit()) => {
            name.to_owned()
        }
        _ => host,
    }
}

/// The loopback names and the `--addr` host (unless a wildcard).
fn default_hosts(addr: SocketAddr) -> Vec<String> {
    let mut hosts: Vec<String> = ["localhost", "127.0.0.1", "::1"]
        .iter()
        .map(|h| (*h).to_owned())
        .collect();
    let ip = addr.ip();
    if !ip.is_unspecified() && !ip.is_loopback() {
        hosts.push(ip.to_string());
    }
    hosts
}

/// `scheme://authority` → `authority` with the default port made explicit.
fn origin_authority(origin: &str) -> Option<String> {
    let (scheme, authority) = origin.split_once("://")?;
    let default_port = match scheme {
        "http" | "ws" => "80",
        "https" | "wss" => "443",
        _ => return None,
    };
    Some(with_port(authority, default_port))
}

fn with_port(authority: &str, default_port: &str) -> String {
    let has_port = if authority.starts_with('[') {
        authority.contains("]:")
    } else {
        authority.contains(':')
    };
    if has_port {
        authority.to_owned()
    } else {
        format!("{authority}:{default_port}")
    }
}

fn same_authority(host_header: &str, origin_authority: &str) -> bool {
    // The request reached this server over plain HTTP: its Host's default port is 80,
    // unless a proxy in front terminates TLS (then the Origin says 443 and the Host has
    // none): accept either default.
    with_port(host_header, "80") == origin_authority
        || with_port(host_header, "443") == origin_authority
}

/// Whether `addr` is a loopback address (where running without keys is allowed).
pub fn is_loopback(addr: SocketAddr) -> bool {
    match addr.ip() {
        IpAddr::V4(ip) => ip.is_loopback(),
        IpAddr::V6(ip) => ip.is_loopback(),
    }
}

/// The middleware: `Host`, then `Origin`, then the key.
pub async fn guard(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let access = &state.access;
    let path = request.uri().path();
    let checked = if is_probe(path) {
        Ok(())
    } else {
        access
            .check_host(request.headers(), request.uri())
            .and_then(|()| access.check_origin(request.headers(), request.uri()))
            .and_then(|()| access.authorize(request.method(), path, request.headers()))
    };
    match checked {
        Ok(()) => next.run(request).await,
        Err(error) => error.into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::{HeaderValue, Uri};

    fn access(keys: &str) -> Access {
        Access {
            keys: parse_keys(keys, "test").expect("valid keys"),
            allowed_hosts: Some(default_hosts("127.0.0.1:8080".parse().expect("addr"))),
            allowed_origins: vec!["https://app.example".to_owned()],
        }
    }

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut map = HeaderMap::new();
        for (name, value) in pairs {
            map.insert(name.clone(), HeaderValue::from_str(value).expect("a value"));
        }
        map
    }

    #[test]
    fn a_new_key_is_admitted_by_its_own_line_only() {
        let (key, line) = new_key(Scope::Read, "ci reader");
        assert!(key.starts_with(KEY_PREFIX) && key.len() == KEY_PREFIX.len() + 64);
        let entries = parse_keys(&line, "line").expect("the printed line parses");
        assert_eq!(entries.len(), 1);
        assert_eq!(entries[0].scope, Scope::Read);
        assert_eq!(entries[0].label, "ci reader");
        let a = Access {
            keys: entries,
            ..Access::default()
        };
        let get = Method::GET;
        let with = |k: &str| headers(&[(header::AUTHORIZATION, &format!("Bearer {k}"))]);
        assert!(a.authorize(&get, "/v1/jobs", &with(&key)).is_ok());
        let (other, _) = new_key(Scope::Read, "");
        assert_ne!(key, other);
        assert!(matches!(
            a.authorize(&get, "/v1/jobs", &with(&other)),
            Err(ApiError::Unauthorized(_))
        ));
        assert!(matches!(
            a.authorize(&Method::POST, "/v1/jobs", &with(&key)),
            Err(ApiError::Forbidden(_))
        ));
    }

    #[test]
    fn the_hash_is_sha256_of_the_key_text() {
        // SHA-256("abc"), FIPS 180-2 appendix B.1.
        assert_eq!(
            hash_hex("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn keys_text_with_comments_semicolons_and_errors() {
        let h = hash_hex("k");
        let text = format!(
            "# keys\nwrite {h} deploy # the CI\n\n read {}; write {h}",
            h.to_uppercase()
        );
        let keys = parse_keys(&text, "t").expect("valid");
        assert_eq!(keys.len(), 3);
        assert_eq!(keys[0].label, "deploy");
        assert_eq!(keys[1].scope, Scope::Read);
        assert!(parse_keys("admin abc", "t").is_err());
        assert!(parse_keys("read 1234", "t").is_err());
        assert!(parse_keys(&format!("read {}zz", &h[..62]), "t").is_err());
    }

    #[test]
    fn scopes_by_method_and_the_stream_needs_write() {
        assert_eq!(required_scope(&Method::GET, "/v1/jobs"), Scope::Read);
        assert_eq!(required_scope(&Method::HEAD, "/v1/jobs"), Scope::Read);
        assert_eq!(required_scope(&Method::DELETE, "/v1/jobs/x"), Scope::Write);
        assert_eq!(
            required_scope(&Method::GET, "/v1/sessions/s/stream"),
            Scope::Write
        );
        assert!(is_open("/healthz") && is_open("/docs/index.html") && is_open("/openapi.json"));
        assert!(!is_open("/metrics") && !is_open("/v1/jobs"));
    }

    #[test]
    fn hosts_are_compared_without_port() {
        assert_eq!(normalize_host("LocalHost:8080"), "localhost");
        assert_eq!(normalize_host("[::1]:8080"), "::1");
        assert_eq!(normalize_host("::1"), "::1");
        assert_eq!(normalize_host("10.0.0.1"), "10.0.0.1");
        let a = access("");
        let uri = Uri::from_static("/v1/jobs");
        assert!(
            a.check_host(&headers(&[(header::HOST, "127.0.0.1:9")]), &uri)
                .is_ok()
        );
        assert!(
            a.check_host(&headers(&[(header::HOST, "[::1]:9")]), &uri)
                .is_ok()
        );
        assert!(matches!(
            a.check_host(&headers(&[(header::HOST, "rebound.example:8080")]), &uri),
            Err(ApiError::MisdirectedRequest(_))
        ));
        assert!(a.check_host(&HeaderMap::new(), &uri).is_err());
        let any = Access {
            allowed_hosts: None,
            ..Access::default()
        };
        assert!(
            any.check_host(&headers(&[(header::HOST, "x.example")]), &uri)
                .is_ok()
        );
    }

    #[test]
    fn origins_must_be_the_requests_own_or_allowed() {
        let a = access("");
        let uri = Uri::from_static("/v1/jobs");
        let check = |host: &str, origin: &str| {
            a.check_origin(
                &headers(&[(header::HOST, host), (header::ORIGIN, origin)]),
                &uri,
            )
        };
        assert!(check("localhost:8080", "http://localhost:8080").is_ok());
        assert!(check("localhost", "http://localhost").is_ok());
        assert!(check("localhost", "http://localhost:80").is_ok());
        assert!(check("localhost:8080", "https://app.example").is_ok());
        assert!(check("localhost:8080", "http://localhost:3000").is_err());
        assert!(check("localhost:8080", "https://evil.example").is_err());
        assert!(check("localhost:8080", "null").is_err());
        assert!(
            a.check_origin(&headers(&[(header::HOST, "localhost")]), &uri)
                .is_ok()
        );
    }
}
