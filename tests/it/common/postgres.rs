//! A real PostgreSQL server for one test: `initdb` into a temporary directory, `pg_ctl start`
//! on a free port, password authentication, stopped and removed when dropped.
//!
//! `initdb` refuses to run as root, and the tests do run as root on CI: then every server
//! command runs as `nobody` through `runuser -u nobody --` (util-linux, in Debian's base
//! system), and the temporary directory is handed to `nobody` first. As any other user the
//! commands run directly.
//!
//! The binaries are found in `$TDSTEER_PG_BIN`, else the newest /usr/lib/postgresql/*/bin
//! (Debian's `postgresql` package). Without them the caller skips, printing one line, unless
//! `TDSTEER_REQUIRE_POSTGRES=1`, which turns a missing server into a failure (CI).

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use super::free_port;

/// User and password of the test servers.
pub const USER: &str = "tdsteer";
/// The password of [`USER`].
pub const PASSWORD: &str = "pg-test-secret";

/// A running server; stopped (immediate mode) and deleted on drop.
pub struct PgServer {
    bin: PathBuf,
    dir: tempfile::TempDir,
    /// Its port on 127.0.0.1.
    pub port: u16,
    run_as: Option<String>,
}

fn required() -> bool {
    std::env::var("TDSTEER_REQUIRE_POSTGRES").is_ok_and(|v| v == "1")
}

fn find_bin() -> Option<PathBuf> {
    if let Ok(dir) = std::env::var("TDSTEER_PG_BIN") {
        return Some(PathBuf::from(dir));
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .filter_map(|e| {
            let e = e.ok()?;
            let v: u32 = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((v, bin))
        })
        .collect();
    versions.sort();
    versions.pop().map(|(_, bin)| bin)
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions and touches no memory.
    unsafe { libc::geteuid() == 0 }
}

impl PgServer {
    /// Start a server, or `None` (after printing why) when none can be started here and
    /// `TDSTEER_REQUIRE_POSTGRES` is not `1`.
    pub fn start() -> Option<Self> {
        match Self::try_start() {
            Ok(server) => Some(server),
            Err(reason) if required() => {
                panic!("TDSTEER_REQUIRE_POSTGRES=1 but no PostgreSQL server: {reason}")
            }
            Err(reason) => {
                eprintln!(
                    "skipping: no PostgreSQL server ({reason}); install the postgresql package \
                     or set TDSTEER_PG_BIN (TDSTEER_REQUIRE_POSTGRES=1 makes this a failure)"
                );
                None
            }
        }
    }

    fn try_start() -> Result<Self, String> {
        let bin = find_bin().ok_or("no initdb under /usr/lib/postgresql/*/bin")?;
        let dir = tempfile::Builder::new()
            .prefix("tdsteer-pg-")
            .tempdir()
            .map_err(|e| format!("a temporary directory: {e}"))?;
        let run_as = is_root().then(|| "nobody".to_owned());
        let pwfile = dir.path().join("pw");
        std::fs::write(&pwfile, PASSWORD).map_err(|e| e.to_string())?;
        if let Some(user) = &run_as {
            let uid = user_id(user)?;
            for path in [dir.path(), pwfile.as_path()] {
                std::os::unix::fs::chown(path, Some(uid), None)
                    .map_err(|e| format!("chown {}: {e}", path.display()))?;
            }
            std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o700))
                .map_err(|e| e.to_string())?;
        }
        let mut server = Self {
            bin,
            dir,
            port: 0,
            run_as,
        };
        let data = server.data();
        server.run(
            "initdb",
            &[
                "-D",
                &data,
                "-U",
                USER,
                "--pwfile",
                &pwfile.display().to_string(),
                "--auth",
                "scram-sha-256",
                "-E",
                "UTF8",
                "--no-sync",
            ],
        )?;
        // The port chosen just before the first start, not before initdb (seconds under
        // load, in which another test may bind it), and chosen again if it was taken.
        let mut tries = 0;
        loop {
            server.port = free_port();
            match server.start_again() {
                Ok(()) => return Ok(server),
                Err(error) if tries < 3 && server.port_was_taken() => {
                    tries += 1;
                    eprintln!("port {} taken, another: {error}", server.port);
                }
                Err(error) => return Err(error),
            }
        }
    }

    /// Whether the server's log says its last start found the port in use.
    fn port_was_taken(&self) -> bool {
        std::fs::read_to_string(self.dir.path().join("log"))
            .is_ok_and(|log| log.contains("Address already in use"))
    }

    fn data(&self) -> String {
        self.dir.path().join("data").display().to_string()
    }

    fn run(&self, tool: &str, args: &[&str]) -> Result<(), String> {
        let program = self.bin.join(tool);
        let mut command = match &self.run_as {
            Some(user) => {
                let mut c = Command::new("runuser");
                c.args(["-u", user, "--"]).arg(&program);
                c
            }
            None => Command::new(&program),
        };
        let out = command
            .args(args)
            .current_dir(self.dir.path())
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("{tool}: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{tool} failed: {}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ))
        }
    }

    /// Start the server (again, after [`PgServer::stop`]) on the same port and data.
    pub fn start_again(&self) -> Result<(), String> {
        let options = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c shared_buffers=16MB \
             -c max_connections=100",
            self.port,
            self.dir.path().display()
        );
        let log = self.dir.path().join("log").display().to_string();
        self.run(
            "pg_ctl",
            &[
                "-D",
                &self.data(),
                "-o",
                &options,
                "-l",
                &log,
                "-w",
                "-t",
                "30",
                "start",
            ],
        )
    }

    /// Stop the server at once (`pg_ctl -m immediate`: connections are cut).
    pub fn stop(&self) {
        let _ = self.run(
            "pg_ctl",
            &["-D", &self.data(), "-m", "immediate", "-w", "stop"],
        );
    }

    /// `postgres://tdsteer:…@127.0.0.1:PORT/postgres`.
    pub fn url(&self) -> String {
        format!(
            "postgres://{USER}:{PASSWORD}@127.0.0.1:{}/postgres",
            self.port
        )
    }

    /// The server's log so far (for failure messages).
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("log")).unwrap_or_default()
    }

    /// The data directory's parent (a test's scratch space, owned by the server's user).
    pub fn path(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for PgServer {
    fn drop(&mut self) {
        self.stop();
    }
}

fn user_id(user: &str) -> Result<u32, String> {
    let out = Command::new("id")
        .args(["-u", user])
        .output()
        .map_err(|e| format!("id -u {user}: {e}"))?;
    if !out.status.success() {
        return Err(format!("no user {user} to run PostgreSQL as"));
    }
    String::from_utf8_lossy(&out.stdout)
        .trim()
        .parse()
        .map_err(|e| format!("id -u {user}: {e}"))
}
