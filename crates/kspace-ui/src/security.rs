//! What keeps another web page, or another user of the machine, from
//! driving the robot through the page's server (`docs/ui.md`, "Security"):
//! the session token, the names the server answers to, unguessable page
//! ids, one-time confirmations of a real arm's run, and the rate of
//! obstacle proposals.

use std::net::IpAddr;
use std::time::{Duration, Instant};

/// A fresh random secret: 128 bits from the operating system, as 32
/// lower-case hex digits (the session token, a page's id, a
/// confirmation).
///
/// # Errors
/// When the operating system gives no randomness.
pub fn secret() -> Result<String, String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes).map_err(|e| format!("no randomness from the system: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Compares two secrets in time that does not depend on where they
/// first differ.
pub fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// The host names a request's `Host` (and `Origin`) may carry: loopback
/// names and addresses, and the address the server is bound to. A page
/// served under any other name (DNS rebinding: `evil.example` resolved to
/// 127.0.0.1) is refused.
#[derive(Debug, Clone)]
pub struct Hosts {
    bind: IpAddr,
    port: u16,
}

impl Hosts {
    /// The names of a server bound to `bind`, listening on `port`.
    pub fn new(bind: IpAddr, port: u16) -> Self {
        Self { bind, port }
    }

    /// Whether `host` (a `Host` header: a name or address, and a port)
    /// names this server.
    pub fn allows(&self, host: &str) -> bool {
        let Some((name, port)) = split_host(host) else {
            return false;
        };
        if port.is_some_and(|p| p != self.port) {
            return false;
        }
        if name.eq_ignore_ascii_case("localhost") {
            return true;
        }
        match name
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>()
        {
            Ok(ip) => ip.is_loopback() || (!self.bind.is_unspecified() && ip == self.bind),
            Err(_) => false,
        }
    }

    /// Whether `origin` (an `Origin` header: `http://host:port`) is this
    /// server's own page.
    pub fn allows_origin(&self, origin: &str) -> bool {
        origin
            .strip_prefix("http://")
            .is_some_and(|host| !host.contains('/') && self.allows(host))
    }
}

/// A `Host` header's name and port (`None` when absent); `None` for one
/// that is not a name with an optional port.
fn split_host(host: &str) -> Option<(&str, Option<u16>)> {
    if host.is_empty() || host.len() > 255 {
        return None;
    }
    if let Some(rest) = host.strip_prefix('[') {
        // [v6]:port
        let (addr, after) = rest.split_once(']')?;
        let port = match after.strip_prefix(':') {
            Some(p) => Some(p.parse().ok()?),
            None if after.is_empty() => None,
            None => return None,
        };
        return Some((addr, port));
    }
    match host.rsplit_once(':') {
        Some((name, p)) if !name.contains(':') => Some((name, Some(p.parse().ok()?))),
        Some(_) => None,
        None => Some((host, None)),
    }
}

/// A real arm's run, confirmed by one page for one plan, usable once
/// within [`CONFIRMATION_SECS`].
#[derive(Debug, Clone)]
pub struct Confirmation {
    /// The secret the page sends back with the run.
    pub nonce: String,
    /// The page that asked.
    pub page: String,
    /// The plan it confirmed.
    pub plan: String,
    /// When it lapses.
    pub until: Instant,
}

/// How long a confirmation may wait for its run, seconds.
pub const CONFIRMATION_SECS: u64 = 60;

impl Confirmation {
    /// A fresh confirmation of `plan` by `page`.
    ///
    /// # Errors
    /// When the system gives no randomness.
    pub fn new(page: &str, plan: &str) -> Result<Self, String> {
        Ok(Self {
            nonce: secret()?,
            page: page.to_owned(),
            plan: plan.to_owned(),
            until: Instant::now() + Duration::from_secs(CONFIRMATION_SECS),
        })
    }

    /// Whether `nonce` from `page` confirms `plan` now.
    pub fn confirms(&self, nonce: &str, page: &str, plan: &str) -> bool {
        same_secret(&self.nonce, nonce)
            && same_secret(&self.page, page)
            && self.plan == plan
            && Instant::now() < self.until
    }
}

/// At most one obstacle proposal at a time, and at most one every
/// [`DETECT_INTERVAL`]: each renders two frames and compares them.
#[derive(Debug, Default)]
pub struct DetectGate {
    state: std::sync::Mutex<(bool, Option<Instant>)>,
}

/// The least time between two obstacle proposals.
pub const DETECT_INTERVAL: Duration = Duration::from_millis(500);

impl DetectGate {
    /// Takes the gate: `Ok` with a guard that frees it when dropped, or
    /// the reason to come back later.
    ///
    /// # Errors
    /// A proposal already running, or one too recent.
    pub fn enter(&self) -> Result<DetectPass<'_>, String> {
        let mut s = self
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if s.0 {
            return Err("an obstacle proposal is already running: wait for it".into());
        }
        if s.1.is_some_and(|t| t.elapsed() < DETECT_INTERVAL) {
            return Err(format!(
                "obstacle proposals are limited to one every {} ms: try again",
                DETECT_INTERVAL.as_millis()
            ));
        }
        *s = (true, Some(Instant::now()));
        Ok(DetectPass(self))
    }
}

/// A held [`DetectGate`].
#[derive(Debug)]
pub struct DetectPass<'a>(&'a DetectGate);

impl Drop for DetectPass<'_> {
    fn drop(&mut self) {
        let mut s = self
            .0
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        s.0 = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_are_long_fresh_and_compared_whole() {
        let (a, b) = (secret().expect("random"), secret().expect("random"));
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
        assert!(same_secret(&a, &a.clone()));
        assert!(!same_secret(&a, &b));
        assert!(!same_secret(&a, &a[..31]));
    }

    #[test]
    fn only_loopback_names_and_the_bound_address_are_this_server() {
        let local = Hosts::new("127.0.0.1".parse().expect("ip"), 8080);
        for ok in [
            "localhost:8080",
            "LOCALHOST",
            "127.0.0.1:8080",
            "127.1.2.3:8080",
            "[::1]:8080",
        ] {
            assert!(local.allows(ok), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "localhost.evil.example:8080",
            "127.0.0.1:8081",
            "192.168.1.5:8080",
            "",
            "127.0.0.1:80:80",
            "[::1",
            "127.0.0.1:port",
        ] {
            assert!(!local.allows(bad), "{bad}");
        }
        let lan = Hosts::new("192.168.1.5".parse().expect("ip"), 8080);
        assert!(lan.allows("192.168.1.5:8080") && lan.allows("localhost:8080"));
        let any = Hosts::new("0.0.0.0".parse().expect("ip"), 8080);
        assert!(!any.allows("0.0.0.0:8080") && !any.allows("10.0.0.2:8080"));
        assert!(local.allows_origin("http://127.0.0.1:8080"));
        assert!(!local.allows_origin("http://evil.example:8080"));
        assert!(!local.allows_origin("https://127.0.0.1:8080"));
        assert!(!local.allows_origin("null"));
    }

    #[test]
    fn a_confirmation_is_its_page_s_for_its_plan_and_lapses() {
        let c = Confirmation::new("page", "plan").expect("random");
        assert!(c.confirms(&c.nonce, "page", "plan"));
        assert!(!c.confirms(&c.nonce, "other page", "plan"));
        assert!(!c.confirms(&c.nonce, "page", "another plan"));
        assert!(!c.confirms("guess", "page", "plan"));
        let late = Confirmation {
            until: Instant::now(),
            ..c.clone()
        };
        assert!(!late.confirms(&c.nonce, "page", "plan"));
    }

    #[test]
    fn proposals_run_one_at_a_time_and_not_too_often() {
        let g = DetectGate::default();
        let pass = g.enter().expect("free");
        assert!(g.enter().expect_err("busy").contains("already running"));
        drop(pass);
        assert!(g.enter().expect_err("too soon").contains("limited"));
    }
}
