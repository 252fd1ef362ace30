//! A deployment: which host runs which part of a run, and where each host listens. Read from a
//! TOML file (checked with the file and line of each mistake) or made for hosts on one machine
//! ([`Deployment::per_aircraft`]); the world launcher and every `formation host` read the same
//! one.
//!
//! ```toml
//! run = "field-trial"          # the zenoh key prefix every host of the run shares
//! wait_s = 600                 # how long a host waits for the others (default 600)
//! clocks = "own"               # each host its own clock (default); "shared": one machine's
//!
//! [[host]]
//! name = "world"               # the host that runs the sim is the world host
//! endpoint = "tcp/192.168.1.10:7447"
//! runs = ["sim"]
//!
//! [[host]]
//! name = "a0"
//! endpoint = "tcp/192.168.1.11:7447"
//! runs = ["autopilot 0", "mpc 0"]
//! ```
//!
//! Pure except for [`Endpoint::try_bind`], the check a host makes of its own endpoint before it
//! starts anything.

use crate::bridge::{Clocks, HostRole};
use serde::Deserialize;
use std::fmt;
use thiserror::Error;
use toml::Spanned;

/// How long a host waits for the others when the file does not say.
pub const DEFAULT_WAIT_S: f64 = 600.0;

/// The longest a host may be told to wait for the others: a day.
pub const MAX_WAIT_S: f64 = 86_400.0;

/// Why a deployment is not usable.
#[derive(Debug, Error, PartialEq)]
pub enum DeployError {
    /// The file could not be read.
    #[error("cannot read deployment file {file}: {detail}")]
    Io {
        /// The path.
        file: String,
        /// Why.
        detail: String,
    },
    /// A mistake at a place in the file.
    #[error("{file}:{line}: {message}")]
    At {
        /// The file.
        file: String,
        /// Its line (1-based).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A mistake about the whole file.
    #[error("{file}: {message}")]
    File {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// No host of that name.
    #[error("{file}: no host named {name} (the hosts: {known})")]
    UnknownHost {
        /// The file.
        file: String,
        /// The name asked for.
        name: String,
        /// The names there are.
        known: String,
    },
    /// The endpoint cannot be listened on here.
    #[error("host {host}: cannot listen on {endpoint}: {detail}")]
    Bind {
        /// The host.
        host: String,
        /// Its endpoint.
        endpoint: String,
        /// Why.
        detail: String,
    },
}

/// A part of a run that a host runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Part {
    /// The sim (and with it the launcher: this host is the world host).
    Sim,
    /// Aircraft `i`'s autopilot.
    Autopilot(u32),
    /// Aircraft `i`'s MPC (decentralized).
    Mpc(u32),
}

impl Part {
    /// Reads `sim`, `autopilot N` or `mpc N`.
    pub fn parse(text: &str) -> Option<Self> {
        let mut words = text.split_whitespace();
        let part = match (words.next()?, words.next()) {
            ("sim", None) => Self::Sim,
            ("autopilot", Some(i)) => Self::Autopilot(i.parse().ok()?),
            ("mpc", Some(i)) => Self::Mpc(i.parse().ok()?),
            _ => return None,
        };
        words.next().is_none().then_some(part)
    }

    /// The aircraft it belongs to (none for the sim).
    pub fn aircraft(self) -> Option<u32> {
        match self {
            Self::Sim => None,
            Self::Autopilot(i) | Self::Mpc(i) => Some(i),
        }
    }
}

impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sim => write!(f, "sim"),
            Self::Autopilot(i) => write!(f, "autopilot {i}"),
            Self::Mpc(i) => write!(f, "mpc {i}"),
        }
    }
}

/// A zenoh TCP endpoint, `tcp/ADDRESS:PORT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// As written (`tcp/10.77.0.1:7447`), which is what zenoh is given.
    pub text: String,
    /// The address and port (`10.77.0.1:7447`).
    pub address: String,
}

impl Endpoint {
    /// Reads `tcp/ADDRESS:PORT` (the stack's zenoh has only the TCP transport).
    pub fn parse(text: &str) -> Result<Self, String> {
        let address = text.strip_prefix("tcp/").ok_or_else(|| {
            format!("endpoint \"{text}\": expected tcp/ADDRESS:PORT, e.g. tcp/192.168.1.10:7447")
        })?;
        let port = address
            .rsplit_once(':')
            .and_then(|(host, port)| (!host.is_empty()).then_some(port))
            .and_then(|p| p.parse::<u16>().ok())
            .filter(|&p| p != 0);
        if port.is_none() {
            return Err(format!(
                "endpoint \"{text}\": expected tcp/ADDRESS:PORT with a port 1..=65535"
            ));
        }
        Ok(Self {
            text: text.to_string(),
            address: address.to_string(),
        })
    }

    /// Checks that this machine can listen on the endpoint (binds it and lets it go), so that a
    /// host on the wrong machine, or an address taken, fails before anything starts.
    pub fn try_bind(&self, host: &str) -> Result<(), DeployError> {
        std::net::TcpListener::bind(&self.address)
            .map(drop)
            .map_err(|e| DeployError::Bind {
                host: host.to_string(),
                endpoint: self.text.clone(),
                detail: e.to_string(),
            })
    }
}

/// One host of a deployment.
#[derive(Debug, Clone, PartialEq)]
pub struct Host {
    /// Its name (letters, digits, `-` and `_`: it is part of zenoh keys).
    pub name: String,
    /// Where its zenoh listens; the other hosts connect there.
    pub endpoint: Endpoint,
    /// What it runs.
    pub runs: Vec<Part>,
}

impl Host {
    /// The aircraft whose autopilot and MPC it runs.
    pub fn aircraft(&self) -> Vec<u32> {
        let mut a: Vec<u32> = self.runs.iter().filter_map(|p| p.aircraft()).collect();
        a.sort_unstable();
        a.dedup();
        a
    }

    /// Whether it is the world host (it runs the sim).
    pub fn is_world(&self) -> bool {
        self.runs.contains(&Part::Sim)
    }
}

/// A checked deployment: one world host running the sim alone, and hosts running aircraft's
/// autopilot and MPC together, each part of aircraft 0..N-1 exactly once.
#[derive(Debug, Clone, PartialEq)]
pub struct Deployment {
    /// The zenoh key prefix every host of the run shares.
    pub run: String,
    /// Seconds a host waits for the others to come up.
    pub wait_s: f64,
    /// Whether the hosts share one CLOCK_MONOTONIC (namespaces of one machine) or each has
    /// its own (machines: times are moved across by the offsets the bridges measure).
    pub clocks: Clocks,
    /// The hosts, the world host first.
    pub hosts: Vec<Host>,
    /// The file it came from (for errors).
    pub file: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDeployment {
    run: Option<Spanned<String>>,
    wait_s: Option<Spanned<f64>>,
    #[serde(default)]
    clocks: Clocks,
    #[serde(default)]
    host: Vec<RawHost>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHost {
    name: Spanned<String>,
    endpoint: Spanned<String>,
    runs: Spanned<Vec<Spanned<String>>>,
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl Deployment {
    /// Reads the deployment file at `path`.
    pub fn load(path: &str) -> Result<Self, DeployError> {
        let text = std::fs::read_to_string(path).map_err(|e| DeployError::Io {
            file: path.to_string(),
            detail: e.to_string(),
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Reads a deployment from its text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, DeployError> {
        let at = |offset: usize, message: String| DeployError::At {
            file: file.to_string(),
            line: line_of(text, offset),
            message,
        };
        let raw: RawDeployment = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start);
            at(offset, e.message().trim().to_string())
        })?;
        let run = match raw.run {
            Some(r) if !valid_name(r.get_ref()) => {
                return Err(at(
                    r.span().start,
                    format!(
                        "run \"{}\": use letters, digits, - and _ only (it is a zenoh key)",
                        r.get_ref()
                    ),
                ));
            }
            Some(r) => r.into_inner(),
            None => "deploy".to_string(),
        };
        let wait_s = match raw.wait_s {
            Some(w) if !(*w.get_ref() > 0.0 && *w.get_ref() <= MAX_WAIT_S) => {
                return Err(at(
                    w.span().start,
                    format!("wait_s must be > 0 and at most {MAX_WAIT_S} seconds"),
                ));
            }
            Some(w) => w.into_inner(),
            None => DEFAULT_WAIT_S,
        };
        let mut hosts: Vec<Host> = Vec::new();
        let mut placed: Vec<(Part, String)> = Vec::new();
        let mut world_first = None;
        for h in raw.host {
            let name = h.name.get_ref().clone();
            if !valid_name(&name) {
                return Err(at(
                    h.name.span().start,
                    format!(
                        "host name \"{name}\": use letters, digits, - and _ only (it is a zenoh key)"
                    ),
                ));
            }
            if hosts.iter().any(|o| o.name == name) {
                return Err(at(
                    h.name.span().start,
                    format!("host {name} is named twice"),
                ));
            }
            let endpoint = Endpoint::parse(h.endpoint.get_ref())
                .map_err(|m| at(h.endpoint.span().start, m))?;
            if let Some(o) = hosts.iter().find(|o| o.endpoint == endpoint) {
                return Err(at(
                    h.endpoint.span().start,
                    format!("host {name} has the endpoint of host {}", o.name),
                ));
            }
            let runs_at = h.runs.span().start;
            let mut runs = Vec::new();
            for item in h.runs.into_inner() {
                let part = Part::parse(item.get_ref()).ok_or_else(|| {
                    at(
                        item.span().start,
                        format!(
                            "unknown process \"{}\": expected \"sim\", \"autopilot N\" or \"mpc N\"",
                            item.get_ref()
                        ),
                    )
                })?;
                if let Some(i) = part.aircraft()
                    && i as usize >= shared::limits::MAX_VEHICLES
                {
                    return Err(at(
                        item.span().start,
                        format!(
                            "{part}: aircraft are numbered 0..{}",
                            shared::limits::MAX_VEHICLES - 1
                        ),
                    ));
                }
                if let Some((_, other)) = placed.iter().find(|(p, _)| *p == part) {
                    return Err(at(
                        item.span().start,
                        format!("{part} is placed twice (also on host {other})"),
                    ));
                }
                placed.push((part, name.clone()));
                runs.push(part);
            }
            if runs.is_empty() {
                return Err(at(runs_at, format!("host {name} runs nothing")));
            }
            if runs.contains(&Part::Sim) && runs.len() > 1 {
                return Err(at(
                    runs_at,
                    format!(
                        "host {name} runs the sim: the world host runs the sim alone; put the \
                         aircraft's processes on hosts of their own"
                    ),
                ));
            }
            if runs.contains(&Part::Sim) {
                world_first = Some(hosts.len());
            }
            hosts.push(Host {
                name,
                endpoint,
                runs,
            });
        }
        let whole = |message: String| DeployError::File {
            file: file.to_string(),
            message,
        };
        let Some(w) = world_first else {
            return Err(whole(
                "no host runs the sim: one [[host]] needs runs = [\"sim\"]".into(),
            ));
        };
        let world = hosts.remove(w);
        hosts.insert(0, world);
        let aircraft = placed.iter().filter_map(|(p, _)| p.aircraft()).max();
        for i in 0..aircraft.map_or(0, |a| a + 1) {
            let host_of = |part: Part| placed.iter().find(|(p, _)| *p == part).map(|(_, h)| h);
            match (host_of(Part::Autopilot(i)), host_of(Part::Mpc(i))) {
                (Some(a), Some(m)) if a == m => {}
                (Some(a), Some(m)) => {
                    return Err(whole(format!(
                        "autopilot {i} is on host {a} and mpc {i} on host {m}: an aircraft's \
                         autopilot and MPC run on one host (its own computer)"
                    )));
                }
                (None, _) => return Err(whole(format!("no host runs autopilot {i}"))),
                (_, None) => return Err(whole(format!("no host runs mpc {i}"))),
            }
        }
        if hosts.len() < 2 {
            return Err(whole(
                "only a world host: put the aircraft on hosts of their own".into(),
            ));
        }
        Ok(Self {
            run,
            wait_s,
            clocks: raw.clocks,
            hosts,
            file: file.to_string(),
        })
    }

    /// Every aircraft on a host of its own at `addresses[k + 1]` (the world at `addresses[0]`),
    /// all listening on `port`: the deployment of `--hosts per-aircraft`.
    pub fn per_aircraft(run: &str, addresses: &[String], port: u16, wait_s: f64) -> Self {
        let hosts = addresses
            .iter()
            .enumerate()
            .map(|(k, address)| Host {
                name: host_name(k),
                endpoint: Endpoint {
                    text: format!("tcp/{address}:{port}"),
                    address: format!("{address}:{port}"),
                },
                runs: match k {
                    0 => vec![Part::Sim],
                    k => vec![Part::Autopilot(k as u32 - 1), Part::Mpc(k as u32 - 1)],
                },
            })
            .collect();
        Self {
            run: run.to_string(),
            wait_s,
            clocks: Clocks::Shared,
            hosts,
            file: "(per-aircraft hosts)".into(),
        }
    }

    /// The text of a deployment file that reads back as this one.
    pub fn to_toml(&self) -> String {
        let clocks = match self.clocks {
            Clocks::Shared => "shared",
            Clocks::Own => "own",
        };
        let mut out = format!(
            "run = \"{}\"\nwait_s = {}\nclocks = \"{clocks}\"\n",
            self.run, self.wait_s
        );
        for h in &self.hosts {
            let runs: Vec<String> = h.runs.iter().map(|p| format!("\"{p}\"")).collect();
            out += &format!(
                "\n[[host]]\nname = \"{}\"\nendpoint = \"{}\"\nruns = [{}]\n",
                h.name,
                h.endpoint.text,
                runs.join(", ")
            );
        }
        out
    }

    /// The world host (it runs the sim).
    pub fn world(&self) -> &Host {
        &self.hosts[0]
    }

    /// The host of each aircraft, in aircraft order.
    pub fn aircraft_hosts(&self) -> Vec<String> {
        (0..self.vehicles() as u32)
            .map(|i| {
                self.host_of(Part::Mpc(i))
                    .map(|h| h.name.clone())
                    .unwrap_or_default()
            })
            .collect()
    }

    /// The aircraft the deployment places (0..N).
    pub fn vehicles(&self) -> usize {
        self.hosts
            .iter()
            .flat_map(|h| h.aircraft())
            .max()
            .map_or(0, |a| a as usize + 1)
    }

    /// The host named `name`.
    pub fn host(&self, name: &str) -> Result<&Host, DeployError> {
        self.hosts
            .iter()
            .find(|h| h.name == name)
            .ok_or_else(|| DeployError::UnknownHost {
                file: self.file.clone(),
                name: name.to_string(),
                known: self.host_names().join(", "),
            })
    }

    fn host_names(&self) -> Vec<String> {
        self.hosts.iter().map(|h| h.name.clone()).collect()
    }

    /// The host that runs `part`.
    pub fn host_of(&self, part: Part) -> Option<&Host> {
        self.hosts.iter().find(|h| h.runs.contains(&part))
    }

    /// The hosts other than `name`.
    pub fn peers_of(&self, name: &str) -> Vec<&Host> {
        self.hosts.iter().filter(|h| h.name != name).collect()
    }

    /// What host `host`'s bridge carries.
    pub fn role_of(&self, host: &Host) -> HostRole {
        if host.is_world() {
            HostRole::World
        } else {
            HostRole::Aircraft(host.aircraft())
        }
    }

    /// Checks the deployment against a scenario of `vehicles` aircraft in the decentralized
    /// mode (`decentralized`): every aircraft placed, none beyond the scenario's.
    pub fn check_scenario(&self, vehicles: usize, decentralized: bool) -> Result<(), DeployError> {
        let whole = |message: String| DeployError::File {
            file: self.file.clone(),
            message,
        };
        if !decentralized {
            return Err(whole(
                "a deployment puts each aircraft's MPC on its own host: it needs the \
                 decentralized mode (--mode decentralized)"
                    .into(),
            ));
        }
        let placed = self.vehicles();
        if placed != vehicles {
            return Err(whole(format!(
                "it places aircraft 0..{} but the scenario has {vehicles} (0..{})",
                placed.saturating_sub(1),
                vehicles.saturating_sub(1)
            )));
        }
        Ok(())
    }
}

/// The name of host `k` of [`Deployment::per_aircraft`] (0: `world`, k: `a{k-1}`).
pub fn host_name(k: usize) -> String {
    if k == 0 {
        "world".into()
    } else {
        format!("a{}", k - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
run = "trial"
[[host]]
name = "a0"
endpoint = "tcp/10.0.0.2:7447"
runs = ["autopilot 0", "mpc 0"]
[[host]]
name = "world"
endpoint = "tcp/10.0.0.1:7447"
runs = ["sim"]
[[host]]
name = "a1"
endpoint = "tcp/10.0.0.3:7447"
runs = ["autopilot 1", "mpc 1"]
"#;

    fn err(text: &str) -> String {
        Deployment::from_toml_str(text, "d.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_good_file_reads_with_the_world_first() {
        let d = Deployment::from_toml_str(GOOD, "d.toml").unwrap();
        assert_eq!(d.world().name, "world");
        assert_eq!(d.vehicles(), 2);
        assert_eq!(d.wait_s, DEFAULT_WAIT_S);
        assert_eq!(
            d.role_of(d.host("a1").unwrap()),
            HostRole::Aircraft(vec![1])
        );
        assert_eq!(d.host_of(Part::Mpc(0)).unwrap().name, "a0");
        assert!(d.check_scenario(2, true).is_ok());
        assert!(d.check_scenario(3, true).is_err());
        assert!(d.check_scenario(2, false).is_err());
        // Its own text reads back as itself.
        let again = Deployment::from_toml_str(&d.to_toml(), "d.toml").unwrap();
        assert_eq!(again.hosts, d.hosts);
        assert_eq!(again.run, d.run);
        assert_eq!(again.clocks, Clocks::Own);
        assert_eq!(d.aircraft_hosts(), ["a0", "a1"]);
        let shared = format!("clocks = \"shared\"\n{GOOD}");
        let d = Deployment::from_toml_str(&shared, "d.toml").unwrap();
        assert_eq!(d.clocks, Clocks::Shared);
        assert!(err(&format!("clocks = \"gps\"\n{GOOD}")).starts_with("d.toml:1: unknown variant"));
    }

    #[test]
    fn mistakes_name_their_line() {
        let unknown = GOOD.replace("\"mpc 1\"", "\"radar 1\"");
        assert_eq!(
            err(&unknown),
            "d.toml:14: unknown process \"radar 1\": expected \"sim\", \"autopilot N\" or \"mpc N\""
        );
        let twice = GOOD.replace("\"mpc 1\"", "\"mpc 0\"");
        assert_eq!(
            err(&twice),
            "d.toml:14: mpc 0 is placed twice (also on host a0)"
        );
        let port = GOOD.replace("10.0.0.3:7447", "10.0.0.3");
        assert!(err(&port).starts_with("d.toml:13: endpoint \"tcp/10.0.0.3\""));
        let udp = GOOD.replace("tcp/10.0.0.3", "udp/10.0.0.3");
        assert!(err(&udp).starts_with("d.toml:13: endpoint"));
        let big = GOOD.replace("\"mpc 1\"", "\"mpc 4294967295\"");
        assert_eq!(
            err(&big),
            "d.toml:14: mpc 4294967295: aircraft are numbered 0..15"
        );
        let wait = format!("wait_s = 1e20\n{GOOD}");
        assert!(err(&wait).starts_with("d.toml:1: wait_s must be > 0 and at most"));
        let key = GOOD.replace("run = \"trial\"", "runn = \"trial\"");
        assert!(
            err(&key).starts_with("d.toml:2: unknown field `runn`"),
            "{}",
            err(&key)
        );
        let dup = GOOD.replace("name = \"a1\"", "name = \"a0\"");
        assert_eq!(err(&dup), "d.toml:12: host a0 is named twice");
    }

    #[test]
    fn the_whole_file_is_checked() {
        let split = GOOD
            .replace("\"autopilot 1\", \"mpc 1\"", "\"autopilot 1\"")
            .replace(
                "\"autopilot 0\", \"mpc 0\"",
                "\"autopilot 0\", \"mpc 0\", \"mpc 1\"",
            );
        assert!(err(&split).contains("autopilot 1 is on host a1 and mpc 1 on host a0"));
        let no_sim = GOOD.replace("runs = [\"sim\"]", "runs = [\"mpc 2\"]");
        assert!(err(&no_sim).contains("no host runs the sim"));
        let sim_and_more = GOOD.replace("[\"sim\"]", "[\"sim\", \"autopilot 2\"]");
        assert!(err(&sim_and_more).contains("runs the sim alone"));
        let gap = GOOD.replace("autopilot 1\", \"mpc 1", "autopilot 2\", \"mpc 2");
        assert!(err(&gap).contains("no host runs autopilot 1"));
        let d = Deployment::from_toml_str(GOOD, "d.toml").unwrap();
        assert_eq!(
            d.host("a7").unwrap_err().to_string(),
            "d.toml: no host named a7 (the hosts: world, a0, a1)"
        );
    }

    #[test]
    fn per_aircraft_places_each_aircraft_on_its_own_host() {
        let addresses: Vec<String> = (1..=4).map(|k| format!("10.77.0.{k}")).collect();
        let d = Deployment::per_aircraft("r", &addresses, 7447, 30.0);
        assert_eq!(d.vehicles(), 3);
        assert_eq!(d.hosts[2].name, "a1");
        assert_eq!(d.hosts[2].endpoint.text, "tcp/10.77.0.3:7447");
        let again = Deployment::from_toml_str(&d.to_toml(), "x").unwrap();
        assert_eq!(again.hosts, d.hosts);
        assert_eq!(again.clocks, Clocks::Shared);
    }

    #[test]
    fn an_endpoint_of_another_machine_cannot_be_bound() {
        // TEST-NET-1 (RFC 5737) is on no interface of this machine.
        let e = Endpoint::parse("tcp/192.0.2.1:7447").unwrap();
        let msg = e.try_bind("a0").unwrap_err().to_string();
        assert!(
            msg.starts_with("host a0: cannot listen on tcp/192.0.2.1:7447: "),
            "{msg}"
        );
        assert!(Endpoint::parse("tcp/127.0.0.1:0").is_err());
    }
}

#[cfg(test)]
mod shipped {
    #[test]
    fn the_shipped_example_reads() {
        let d = super::Deployment::from_toml_str(
            include_str!("../../deploy/triangle.toml"),
            "deploy/triangle.toml",
        )
        .unwrap();
        assert_eq!(d.vehicles(), 3);
        assert_eq!(d.world().endpoint.text, "tcp/192.168.1.10:7447");
    }
}
