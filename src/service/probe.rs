//! `tdsteer healthcheck`: GET `/readyz` of a running service and succeed on 200. The
//! container image has no shell and no curl, so its HEALTHCHECK runs the binary itself.

use std::io::{Read, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpStream};
use std::time::Duration;

use anyhow::{Context, bail};

/// How long the probe waits to connect, and then for the answer.
pub const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// Where to reach a service listening on `addr`: a wildcard address is reached on loopback.
pub fn probe_target(addr: SocketAddr) -> SocketAddr {
    let ip = match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(ip) if ip.is_unspecified() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        ip => ip,
    };
    SocketAddr::new(ip, addr.port())
}

/// GET `/readyz` on the service listening on `addr`; `Ok` when it answers 200.
pub fn check_ready(addr: SocketAddr) -> anyhow::Result<()> {
    let target = probe_target(addr);
    let mut stream = TcpStream::connect_timeout(&target, PROBE_TIMEOUT)
        .with_context(|| format!("cannot connect to {target}"))?;
    stream.set_read_timeout(Some(PROBE_TIMEOUT))?;
    stream.set_write_timeout(Some(PROBE_TIMEOUT))?;
    write!(
        stream,
        "GET /readyz HTTP/1.1\r\nHost: {target}\r\nConnection: close\r\n\r\n"
    )?;
    let mut head = [0u8; 64];
    let mut n = 0;
    // The status line fits in the first bytes: "HTTP/1.1 200 OK".
    while n < 12 {
        let read = stream.read(&mut head[n..]).context("reading the answer")?;
        if read == 0 {
            break;
        }
        n += read;
    }
    let line = String::from_utf8_lossy(&head[..n]);
    let status = line.split_whitespace().nth(1).unwrap_or_default();
    if status == "200" {
        Ok(())
    } else {
        bail!(
            "{target}/readyz answered {:?}",
            line.lines().next().unwrap_or_default()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcard_addresses_are_probed_on_loopback() {
        let a: SocketAddr = "0.0.0.0:8080".parse().expect("an address");
        assert_eq!(
            probe_target(a),
            "127.0.0.1:8080".parse().expect("an address")
        );
        let b: SocketAddr = "[::]:9".parse().expect("an address");
        assert_eq!(probe_target(b), "[::1]:9".parse().expect("an address"));
        let c: SocketAddr = "10.1.2.3:80".parse().expect("an address");
        assert_eq!(probe_target(c), c);
    }

    #[test]
    fn a_closed_port_fails_the_probe() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
        let addr = listener.local_addr().expect("an address");
        drop(listener);
        assert!(check_ready(addr).is_err());
    }
}
