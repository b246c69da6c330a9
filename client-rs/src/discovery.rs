//! Service discovery: `dns:` targets, every address behind one DNS name (a Kubernetes headless
//! Service) as one server each.
//!
//! The forms are gRPC's name syntax (`dns:[//AUTHORITY/]NAME:PORT`) plus a TLS variant:
//!
//! - `dns:///NAME:PORT` (or `dns:NAME:PORT`): NAME resolved with the system's resolver
//!   configuration (`/etc/resolv.conf`: its name servers, search domains and `ndots`, so a short
//!   in-cluster name such as `env-server.ns.svc` resolves as it does for every other program;
//!   `/etc/hosts` first).
//! - `dns://DNS_IP:DNS_PORT/NAME:PORT` (DNS_PORT defaults to 53): NAME asked of that DNS server
//!   only, as given (no search domains, no hosts file).
//! - `dns+https:` in front of either form instead of `dns:`: each server is reached over TLS, and
//!   its certificate must be valid for NAME (not for the address it resolved to).
//!
//! Every A and AAAA record is one server, `http://IP:PORT` (`https://` for `dns+https:`). PORT is
//! required: env-server has no conventional port that could be a default.

use std::net::{IpAddr, SocketAddr};

use hickory_resolver::TokioResolver;
use hickory_resolver::config::{
    ConnectionConfig, LookupIpStrategy, NameServerConfig, ResolveHosts, ResolverConfig,
};
use hickory_resolver::net::runtime::TokioRuntimeProvider;
use hickory_resolver::proto::rr::Name;

use crate::Error;

/// The forms a `dns` target takes, for error messages.
pub const DNS_FORMS: &str =
    "dns:///NAME:PORT, dns://DNS_IP:DNS_PORT/NAME:PORT, or the same with dns+https: for TLS";

/// A parsed `dns:` or `dns+https:` target.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DnsTarget {
    target: String,
    authority: Option<SocketAddr>,
    name: String,
    port: u16,
    tls: bool,
}

impl DnsTarget {
    /// Whether `url` is meant as a discovery target (it starts with `dns:` or `dns+`); such a
    /// string is parsed by [`DnsTarget::parse`] and never taken for a server URL.
    pub fn is_dns(url: &str) -> bool {
        url.starts_with("dns:") || url.starts_with("dns+")
    }

    /// Parses `target`; the error names it and says which part is wrong.
    pub fn parse(target: &str) -> Result<Self, Error> {
        let bad = |why: String| Error::Url {
            url: target.to_owned(),
            why,
        };
        let (tls, rest) = if let Some(r) = target.strip_prefix("dns+https:") {
            (true, r)
        } else if let Some(r) = target.strip_prefix("dns:") {
            (false, r)
        } else {
            return Err(bad(format!("expected {DNS_FORMS}")));
        };
        // `//AUTHORITY/NAME:PORT` (AUTHORITY may be empty) or `NAME:PORT`.
        let (authority, hostport) = match rest.strip_prefix("//") {
            Some(r) => {
                let (a, h) = r.split_once('/').ok_or_else(|| {
                    bad(format!(
                        "no '/' after the DNS server part: expected {DNS_FORMS}"
                    ))
                })?;
                (Some(a), h)
            }
            None => (None, rest),
        };
        let authority = match authority.filter(|a| !a.is_empty()) {
            None => None,
            Some(a) => Some(
                a.parse::<SocketAddr>()
                    .or_else(|_| a.parse::<IpAddr>().map(|ip| SocketAddr::new(ip, 53)))
                    .map_err(|_| {
                        bad(format!(
                            "the DNS server {a:?} is not IP[:PORT] (a bracketed [IPv6]:PORT for IPv6)"
                        ))
                    })?,
            ),
        };
        let (name, port) = split_host_port(hostport).map_err(|why| bad(why.to_owned()))?;
        if name.parse::<IpAddr>().is_err() {
            Name::from_ascii(name).map_err(|e| bad(format!("{name:?} is not a DNS name: {e}")))?;
            if !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '.' | '_'))
            {
                return Err(bad(format!(
                    "{name:?} is not a DNS name (letters, digits, '-', '_' and '.' only)"
                )));
            }
        }
        Ok(Self {
            target: target.to_owned(),
            authority,
            name: name.to_owned(),
            port,
            tls,
        })
    }

    /// The target as given.
    pub fn target(&self) -> &str {
        &self.target
    }

    /// The name resolved (and, with TLS, the name the certificates must be valid for).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The servers' port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Whether the servers are reached over TLS (`dns+https:`).
    pub fn tls(&self) -> bool {
        self.tls
    }

    /// The DNS server asked, when the target names one.
    pub fn authority(&self) -> Option<SocketAddr> {
        self.authority
    }

    /// The URL of the server at `ip`.
    pub fn url_of(&self, ip: IpAddr) -> String {
        let scheme = if self.tls { "https" } else { "http" };
        format!("{scheme}://{}", SocketAddr::new(ip, self.port))
    }

    /// Every A and AAAA address behind the name now, ascending and without duplicates; an error
    /// names the target when the lookup fails or finds no address. Each call asks afresh (no
    /// cache is kept between calls).
    pub async fn resolve(&self) -> Result<Vec<IpAddr>, Error> {
        let fail = |why: String| Error::Resolve {
            target: self.target.clone(),
            why,
        };
        let mut builder = match self.authority {
            Some(dns) => {
                let mut udp = ConnectionConfig::udp();
                udp.port = dns.port();
                let mut tcp = ConnectionConfig::tcp();
                tcp.port = dns.port();
                let ns = NameServerConfig::new(dns.ip(), true, vec![udp, tcp]);
                let mut b = TokioResolver::builder_with_config(
                    ResolverConfig::from_name_servers(vec![ns]),
                    TokioRuntimeProvider::default(),
                );
                b.options_mut().use_hosts_file = ResolveHosts::Never;
                b
            }
            None => TokioResolver::builder_tokio()
                .map_err(|e| fail(format!("the system's resolver configuration: {e}")))?,
        };
        builder.options_mut().ip_strategy = LookupIpStrategy::Ipv4AndIpv6;
        let resolver = builder
            .build()
            .map_err(|e| fail(format!("cannot build a resolver: {e}")))?;
        let found = resolver.lookup_ip(self.name.as_str()).await.map_err(|e| {
            if e.is_nx_domain() {
                fail(format!("{} does not exist (NXDOMAIN)", self.name))
            } else if e.is_no_records_found() {
                fail(format!("{} has no A or AAAA record", self.name))
            } else {
                fail(format!("lookup of {} failed: {e}", self.name))
            }
        })?;
        let mut ips: Vec<IpAddr> = found.iter().collect();
        ips.sort();
        ips.dedup();
        if ips.is_empty() {
            return Err(fail(format!("{} has no A or AAAA record", self.name)));
        }
        Ok(ips)
    }
}

/// `NAME:PORT` or `[IPv6]:PORT`.
fn split_host_port(s: &str) -> Result<(&str, u16), &'static str> {
    let (host, port) = if let Some(r) = s.strip_prefix('[') {
        let (h, p) = r
            .split_once(']')
            .ok_or("an IPv6 address needs its closing ']'")?;
        (h, p.strip_prefix(':').ok_or("no :PORT after the name")?)
    } else {
        s.rsplit_once(':').ok_or("no :PORT after the name")?
    };
    if host.is_empty() {
        return Err("no name to resolve");
    }
    if host.contains(['/', '?', '#', '@']) {
        return Err("the name has a character a DNS name cannot have");
    }
    let port: u16 = port
        .parse()
        .map_err(|_| "the port is not a number in 1..=65535")?;
    if port == 0 {
        return Err("the port is not a number in 1..=65535");
    }
    Ok((host, port))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_forms_parse() {
        let t = DnsTarget::parse("dns:///env-server.uavdc.svc:50051").unwrap();
        assert_eq!(
            (t.name(), t.port(), t.tls(), t.authority()),
            ("env-server.uavdc.svc", 50051, false, None)
        );
        assert_eq!(
            t.url_of("10.1.2.3".parse().unwrap()),
            "http://10.1.2.3:50051"
        );
        let t = DnsTarget::parse("dns:env-server:50051").unwrap();
        assert_eq!((t.name(), t.authority()), ("env-server", None));
        let t = DnsTarget::parse("dns://127.0.0.1:5353/envs.test:7000").unwrap();
        assert_eq!(t.authority(), Some("127.0.0.1:5353".parse().unwrap()));
        assert_eq!((t.name(), t.port()), ("envs.test", 7000));
        let t = DnsTarget::parse("dns://10.0.0.10/envs:7000").unwrap();
        assert_eq!(t.authority(), Some("10.0.0.10:53".parse().unwrap()));
        let t = DnsTarget::parse("dns+https://[::1]:53/envs.test:443").unwrap();
        assert!(t.tls());
        assert_eq!(t.authority(), Some("[::1]:53".parse().unwrap()));
        assert_eq!(t.url_of("::1".parse().unwrap()), "https://[::1]:443");
        let t = DnsTarget::parse("dns:///[::1]:50051").unwrap();
        assert_eq!(t.name(), "::1");
        assert!(DnsTarget::is_dns("dns:///a:1") && DnsTarget::is_dns("dns+https:///a:1"));
        assert!(!DnsTarget::is_dns("http://a:1"));
    }

    #[test]
    fn a_malformed_target_is_named_with_what_is_wrong() {
        for (target, why) in [
            ("dns:///env-server", "no :PORT"),
            ("dns:///env-server:", "port"),
            ("dns:///env-server:0", "port"),
            ("dns:///env-server:99999", "port"),
            ("dns:///:50051", "no name"),
            ("dns://127.0.0.1:5353", "no '/'"),
            ("dns://dns.local/env:1", "not IP[:PORT]"),
            ("dns:///env server:1", "not a DNS name"),
            ("dns:///env/x:1", "cannot have"),
            ("dns+http:///env:1", "dns+https:"),
            ("dns:///[::1:50051", "closing ']'"),
        ] {
            let e = DnsTarget::parse(target).unwrap_err().to_string();
            assert!(e.contains(target) && e.contains(why), "{target}: {e}");
        }
    }
}
