//! Hosts on one machine: each a Linux network namespace of its own, all joined by veth links to
//! one Linux bridge in the root namespace, so that their processes can reach each other only
//! over the network. Made with `ip` (iproute2), which needs root; everything is removed at the
//! end, and what a crashed run left is removed by the next ([`remove_stale`]).
//!
//! Names carry the launcher's pid (`fm<pid>-<host>` for a namespace, `fm<pid>v<k>` for the
//! root end of host k's veth, `fm<pid>br` for the bridge), so a run knows what is its own and
//! what belongs to a launcher that is gone.

use std::process::Command;
use thiserror::Error;

/// Why the namespaces could not be made or changed.
#[derive(Debug, Error)]
pub enum NetError {
    /// Namespaces need root.
    #[error("making a network namespace per host needs root (this run is uid {0})")]
    NotRoot(u32),
    /// `ip` could not be run.
    #[error("cannot run `ip {args}`: {source}")]
    Spawn {
        /// Its arguments.
        args: String,
        /// Why.
        source: std::io::Error,
    },
    /// `ip` failed.
    #[error("`ip {args}` failed: {stderr}")]
    Failed {
        /// Its arguments.
        args: String,
        /// What it said.
        stderr: String,
    },
    /// A namespace could not be entered.
    #[error("cannot enter network namespace {name}: {detail}")]
    Enter {
        /// The namespace.
        name: String,
        /// Why.
        detail: String,
    },
}

fn ip(args: &[&str]) -> Result<(), NetError> {
    let joined = args.join(" ");
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|source| NetError::Spawn {
            args: joined.clone(),
            source,
        })?;
    if out.status.success() {
        Ok(())
    } else {
        Err(NetError::Failed {
            args: joined,
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        })
    }
}

/// One host's namespace.
#[derive(Debug, Clone)]
pub struct NetHost {
    /// The host's name in the deployment.
    pub host: String,
    /// The namespace (`/run/netns/<ns>`).
    pub ns: String,
    /// The root end of its veth: taking it down cuts the host off.
    pub veth: String,
    /// Its address (on `10.77.0.0/24`).
    pub address: String,
}

/// The namespaces of one run.
#[derive(Debug)]
pub struct Namespaces {
    prefix: String,
    hosts: Vec<NetHost>,
}

/// The prefix of every name a launcher of pid `pid` makes.
pub fn prefix_of(pid: u32) -> String {
    format!("fm{pid}")
}

/// Fails unless this process runs as root.
pub fn check_root() -> Result<(), NetError> {
    let uid = nix::unistd::geteuid().as_raw();
    if uid == 0 {
        Ok(())
    } else {
        Err(NetError::NotRoot(uid))
    }
}

impl Namespaces {
    /// Makes a namespace for each of `hosts` (at most 250), with its veth on one bridge, and
    /// addresses 10.77.0.1, .2, ... in order.
    pub fn create(pid: u32, hosts: &[String]) -> Result<Self, NetError> {
        check_root()?;
        let prefix = prefix_of(pid);
        let mut made = Self {
            prefix: prefix.clone(),
            hosts: Vec::new(),
        };
        let bridge = format!("{prefix}br");
        let result = (|| {
            ip(&["link", "add", "name", &bridge, "type", "bridge"])?;
            ip(&["link", "set", &bridge, "up"])?;
            for (k, host) in hosts.iter().enumerate() {
                let ns = format!("{prefix}-{host}");
                let veth = format!("{prefix}v{k}");
                let peer = format!("{prefix}p{k}");
                let address = format!("10.77.0.{}", k + 1);
                ip(&["netns", "add", &ns])?;
                made.hosts.push(NetHost {
                    host: host.clone(),
                    ns: ns.clone(),
                    veth: veth.clone(),
                    address: address.clone(),
                });
                ip(&["link", "add", &veth, "type", "veth", "peer", "name", &peer])?;
                ip(&["link", "set", &veth, "master", &bridge])?;
                ip(&["link", "set", &veth, "up"])?;
                ip(&["link", "set", &peer, "netns", &ns])?;
                let inside = |args: &[&str]| {
                    let mut a = vec!["-n", ns.as_str()];
                    a.extend_from_slice(args);
                    ip(&a)
                };
                inside(&["link", "set", "lo", "up"])?;
                inside(&["addr", "add", &format!("{address}/24"), "dev", &peer])?;
                inside(&["link", "set", &peer, "up"])?;
            }
            Ok(())
        })();
        match result {
            Ok(()) => Ok(made),
            Err(e) => {
                made.remove();
                Err(e)
            }
        }
    }

    /// The hosts, in the order given.
    pub fn hosts(&self) -> &[NetHost] {
        &self.hosts
    }

    /// Host `host`'s namespace.
    pub fn host(&self, host: &str) -> Option<&NetHost> {
        self.hosts.iter().find(|h| h.host == host)
    }

    /// Takes host `host`'s link down (`up` false) or up again.
    pub fn set_link(&self, host: &str, up: bool) -> Result<(), NetError> {
        let h = self.host(host).ok_or_else(|| NetError::Failed {
            args: format!("link set ... ({host})"),
            stderr: format!("no host {host} in this run"),
        })?;
        set_veth(&h.veth, up)
    }

    /// Removes everything this run made (what is already gone is no error).
    pub fn remove(&mut self) {
        for h in self.hosts.drain(..) {
            let _ = ip(&["link", "del", &h.veth]);
            let _ = ip(&["netns", "del", &h.ns]);
        }
        let _ = ip(&["link", "del", &format!("{}br", self.prefix)]);
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        self.remove();
    }
}

/// Takes the veth `veth` (a host's root end, [`NetHost::veth`]) down or up.
pub fn set_veth(veth: &str, up: bool) -> Result<(), NetError> {
    ip(&["link", "set", veth, if up { "up" } else { "down" }])
}

/// Whether `pid` is a live process.
fn alive(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
}

/// The pid in a name this module made (`fm<pid>...`), if it is one.
fn owner(name: &str) -> Option<u32> {
    let digits: String = name
        .strip_prefix("fm")?
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    let rest = &name[2 + digits.len()..];
    let ours = rest.starts_with('-') || rest.starts_with('v') || rest == "br";
    (ours && !digits.is_empty())
        .then(|| digits.parse().ok())
        .flatten()
}

/// The network namespaces present (`netns`) and the links (`link`), by name.
fn present() -> (Vec<String>, Vec<String>) {
    let out = |args: &[&str]| {
        Command::new("ip")
            .args(args)
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    };
    // "fm12-world (id: 3)" -> "fm12-world"; "12: fm12v0@if11: <...>" -> "fm12v0".
    let namespaces = out(&["netns", "list"])
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect();
    let links = out(&["-o", "link", "show"])
        .lines()
        .filter_map(|l| l.split(':').nth(1))
        .map(|n| n.trim().split('@').next().unwrap_or("").to_string())
        .collect();
    (namespaces, links)
}

/// Removes the namespaces, veths and bridges that launchers no longer alive left behind (a
/// crash, a kill -9); returns their names.
pub fn remove_stale() -> Vec<String> {
    let stale = |name: &String| owner(name).is_some_and(|pid| !alive(pid));
    let (namespaces, links) = present();
    let gone_ns = namespaces
        .into_iter()
        .filter(|n| stale(n) && ip(&["netns", "del", n]).is_ok());
    let gone_links = links
        .into_iter()
        .filter(|n| stale(n) && ip(&["link", "del", n]).is_ok());
    gone_ns.chain(gone_links).collect()
}

/// Every name of this module's still present for the launcher of `pid` (for the tests that
/// prove nothing is left).
pub fn left_behind(pid: u32) -> Vec<String> {
    let (namespaces, links) = present();
    namespaces
        .into_iter()
        .chain(links)
        .filter(|n| owner(n) == Some(pid))
        .collect()
}

/// Opens host `ns`'s namespace, for a child to enter before it runs ([`enter`]).
pub fn open(ns: &str) -> Result<std::fs::File, NetError> {
    std::fs::File::open(format!("/run/netns/{ns}")).map_err(|e| NetError::Enter {
        name: ns.to_string(),
        detail: e.to_string(),
    })
}

/// Moves the calling thread into the network namespace `file` ([`open`]): what a child calls
/// between fork and exec.
pub fn enter(file: &std::fs::File) -> std::io::Result<()> {
    nix::sched::setns(file, nix::sched::CloneFlags::CLONE_NEWNET).map_err(std::io::Error::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_tell_their_launcher() {
        assert_eq!(owner("fm1234-world"), Some(1234));
        assert_eq!(owner("fm1234v0"), Some(1234));
        assert_eq!(owner("fm1234br"), Some(1234));
        assert_eq!(owner("fm1234x"), None);
        assert_eq!(owner("fmx"), None);
        assert_eq!(owner("eth0"), None);
    }
}
