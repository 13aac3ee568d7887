//! [`FrankaSim`] (feature `franka`): the franka-sim FCI server (MuJoCo
//! physics, the FR3's protocol v10, the real robot's motion-limit checks)
//! on a free loopback port, for tests and rehearsals without an arm.
//! `cargo xtask test` installs franka-sim in `.cache/franka-sim` and names
//! its Python in `KSPACE_FRANKA_SIM_PYTHON`.

use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use kspace_types::DeviceError;

use crate::{FrankaConfig, FrankaRobot};

/// The variable naming a Python with franka-sim installed.
pub const FRANKA_SIM_PYTHON: &str = "KSPACE_FRANKA_SIM_PYTHON";

/// Set, a test that would skip for want of franka-sim fails instead.
pub const REQUIRE_FRANKA_SIM: &str = "KSPACE_REQUIRE_FRANKA_SIM";

/// A running franka-sim server, killed on drop.
#[derive(Debug)]
pub struct FrankaSim {
    child: Child,
    port: u16,
}

impl FrankaSim {
    /// Starts `fixtures/franka-sim/serve.py` of the project at `root` with
    /// `python`, its output to `log`, and waits until it listens.
    ///
    /// # Errors
    /// [`DeviceError::Unavailable`] when the server cannot start or does not
    /// listen within 60 s.
    pub fn start(python: &Path, root: &Path, log: &Path) -> Result<Self, DeviceError> {
        let fail = |e: String| DeviceError::Unavailable(format!("franka-sim: {e}"));
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(|e| fail(format!("no free loopback port: {e}")))?
            .port();
        let out = std::fs::File::create(log).map_or_else(|_| Stdio::null(), Stdio::from);
        let child = Command::new(python)
            .arg("-u")
            .arg(root.join("fixtures/franka-sim/serve.py"))
            .arg(port.to_string())
            .env("FR3_MJCF", root.join("fixtures/franka-sim/fr3.xml"))
            .stdout(out)
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| fail(format!("cannot start {}: {e}", python.display())))?;
        let mut server = Self { child, port };
        let deadline = Instant::now() + Duration::from_secs(60);
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            if let Ok(Some(status)) = server.child.try_wait() {
                return Err(fail(format!("exited with {status} before listening")));
            }
            if Instant::now() > deadline {
                return Err(fail("did not listen within 60 s".into()));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        // The probe connection used the server's one client slot; give it a
        // moment to get ready for the next.
        std::thread::sleep(Duration::from_millis(1500));
        Ok(server)
    }

    /// From `KSPACE_FRANKA_SIM_PYTHON`, or `None` (with the reason on
    /// stderr) when it is not set: how tests skip without the server,
    /// unless [`REQUIRE_FRANKA_SIM`] is set (as `cargo xtask test` sets
    /// it), when a skip is a failure.
    ///
    /// # Panics
    /// When the variable is set but the server does not start, or it is
    /// not set and [`REQUIRE_FRANKA_SIM`] is.
    pub fn from_env(test: &str, root: &Path, log: &Path) -> Option<Self> {
        let Some(python) = std::env::var_os(FRANKA_SIM_PYTHON) else {
            assert!(
                std::env::var_os(REQUIRE_FRANKA_SIM).is_none(),
                "{test}: {REQUIRE_FRANKA_SIM} is set and {FRANKA_SIM_PYTHON} is not: the test must run, not skip"
            );
            eprintln!(
                "skipped {test}: {FRANKA_SIM_PYTHON} is not set (a Python with franka-sim; `cargo xtask test` provides one)"
            );
            return None;
        };
        match Self::start(&PathBuf::from(python), root, log) {
            Ok(s) => Some(s),
            Err(e) => panic!("{test}: {e}"),
        }
    }

    /// `127.0.0.1:PORT`.
    pub fn host(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// Connects, retrying for up to 20 s while the server gets ready.
    ///
    /// # Errors
    /// The last connection error.
    pub fn connect(&self) -> Result<FrankaRobot, DeviceError> {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            match FrankaRobot::connect(FrankaConfig::new(&self.host())) {
                Ok(r) => return Ok(r),
                Err(e) if Instant::now() < deadline => {
                    tracing::info!("retrying the connection to franka-sim: {e}");
                    std::thread::sleep(Duration::from_millis(500));
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Kills the server now (a connection lost mid-motion).
    ///
    /// # Errors
    /// When the process cannot be killed.
    pub fn kill(&mut self) -> std::io::Result<()> {
        self.child.kill()
    }
}

impl Drop for FrankaSim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
