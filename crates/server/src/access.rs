//! Who may connect to the standalone host: the Origin rule that stops other web pages from
//! opening a WebSocket to it (browsers apply no same-origin rule to WebSockets), and the token
//! that a host listening beyond loopback requires of every page request and upgrade.
//!
//! Pure rules on request heads; `uws.rs` reads the heads and applies the verdicts.

use std::net::IpAddr;

/// The parts of an HTTP request head the rules look at.
#[derive(Clone, Debug, Default)]
pub struct RequestHead {
    /// `Origin` (browsers send it on every WebSocket upgrade; other clients need not).
    pub origin: Option<String>,
    /// `Host`, as the client addressed the server.
    pub host: Option<String>,
    /// The URL's `token` query parameter.
    pub query_token: Option<String>,
    /// `Authorization` (`Bearer TOKEN` or `token TOKEN`).
    pub authorization: Option<String>,
    /// `Cookie`.
    pub cookie: Option<String>,
}

/// What to do with a request.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Serve it.
    Allow,
    /// Serve it and set this `Set-Cookie` value, so that the page's own requests (scripts, the
    /// decoder, its WebSocket) carry the token without it in every URL.
    AllowSettingCookie(String),
    /// Refuse it with 403; the reason is logged and sent as the body.
    Refuse(String),
}

/// The host's access rules.
#[derive(Clone, Debug)]
pub struct Access {
    token: Option<String>,
    allowed_origins: Vec<String>,
    loopback: bool,
}

/// Whether a host bound to `address` requires a token: always beyond loopback (anyone who can
/// reach the port could read every served cube), on loopback only when asked.
pub fn token_required(address: IpAddr, asked: bool) -> bool {
    asked || !address.is_loopback()
}

/// A fresh random token: 128 bits from the kernel, as hex.
pub fn random_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

fn normalised_origin(origin: &str) -> String {
    origin.trim().trim_end_matches('/').to_ascii_lowercase()
}

/// True for a `Host` value naming this machine's loopback (`localhost`, `127.x.y.z`, `[::1]`),
/// with or without a port.
fn is_loopback_host(host: &str) -> bool {
    let host = host.trim().to_ascii_lowercase();
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host.as_str(), |(name, port)| {
            if port.chars().all(|c| c.is_ascii_digit()) {
                name
            } else {
                host.as_str()
            }
        })
    };
    name == "localhost" || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Equal in time independent of where the strings differ.
fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Access {
    /// Rules for a host bound to `address`, with `token` required when `Some`, and browser pages
    /// of `allowed_origins` (e.g. `http://localhost:3000`, a frontend dev server) admitted.
    pub fn new(address: IpAddr, token: Option<String>, allowed_origins: &[String]) -> Access {
        Access {
            token,
            allowed_origins: allowed_origins.iter().map(|o| normalised_origin(o)).collect(),
            loopback: address.is_loopback(),
        }
    }

    /// The token required, if any.
    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// The cookie that carries the token for the page's own requests.
    fn cookie_name(&self) -> Option<String> {
        // Named after the token, so that two hosts on one machine (cookies ignore ports) do not
        // overwrite each other's.
        self.token.as_ref().map(|token| format!("cvol-token-{}", &token[..token.len().min(8)]))
    }

    fn presented_token<'a>(&self, head: &'a RequestHead) -> Vec<&'a str> {
        let mut presented = Vec::new();
        if let Some(token) = &head.query_token {
            presented.push(token.as_str());
        }
        if let Some(value) = &head.authorization {
            let value = value.trim();
            for scheme in ["Bearer ", "bearer ", "token ", "Token "] {
                if let Some(token) = value.strip_prefix(scheme) {
                    presented.push(token.trim());
                }
            }
        }
        if let (Some(cookies), Some(name)) = (&head.cookie, self.cookie_name()) {
            for cookie in cookies.split(';') {
                if let Some((key, value)) = cookie.trim().split_once('=') {
                    if key == name {
                        presented.push(value);
                    }
                }
            }
        }
        presented
    }

    fn token_verdict(&self, head: &RequestHead) -> Result<bool, String> {
        let Some(token) = &self.token else { return Ok(false) };
        let presented = self.presented_token(head);
        if presented.iter().any(|p| same_secret(p, token)) {
            // Set the cookie only when it came in the URL (the page's first request).
            Ok(head.query_token.as_deref().is_some_and(|q| same_secret(q, token)))
        } else if presented.is_empty() {
            Err("this host requires a token: add ?token=… (printed when it started) to the URL"
                .into())
        } else {
            Err("wrong token".into())
        }
    }

    fn cookie_for(&self) -> String {
        format!(
            "{}={}; Path=/; HttpOnly; SameSite=Strict",
            self.cookie_name().unwrap_or_default(),
            self.token.as_deref().unwrap_or_default()
        )
    }

    /// A plain GET (the page, its scripts, the decoder).
    pub fn check_page(&self, head: &RequestHead) -> Verdict {
        match self.token_verdict(head) {
            Ok(true) => Verdict::AllowSettingCookie(self.cookie_for()),
            Ok(false) => Verdict::Allow,
            Err(reason) => Verdict::Refuse(reason),
        }
    }

    /// A WebSocket upgrade. Without `Origin` (not a browser) only the token rule applies. A
    /// browser's is admitted when it is the host's own (the page it serves, addressed as the
    /// request's `Host`; on loopback only under a loopback name, so that a page on a rebound DNS
    /// name does not count as our own) or one of the allowed origins.
    pub fn check_upgrade(&self, head: &RequestHead) -> Verdict {
        if let Some(origin) = head.origin.as_deref() {
            let origin = normalised_origin(origin);
            let own = head
                .host
                .as_deref()
                .filter(|host| !self.loopback || is_loopback_host(host))
                .is_some_and(|host| {
                    let host = host.trim().to_ascii_lowercase();
                    origin == format!("http://{host}") || origin == format!("https://{host}")
                });
            if !own && !self.allowed_origins.contains(&origin) {
                return Verdict::Refuse(format!(
                    "origin {origin} may not connect (the host's own page may; others with --allow-origin)"
                ));
            }
        }
        match self.token_verdict(head) {
            Ok(_) => Verdict::Allow,
            Err(reason) => Verdict::Refuse(reason),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{Ipv4Addr, Ipv6Addr};

    fn head(origin: Option<&str>, host: &str) -> RequestHead {
        RequestHead {
            origin: origin.map(String::from),
            host: Some(host.into()),
            ..Default::default()
        }
    }

    #[test]
    fn a_token_is_needed_beyond_loopback_and_on_request() {
        let cases: [(IpAddr, bool, bool); 8] = [
            (Ipv4Addr::LOCALHOST.into(), false, false),
            (Ipv4Addr::new(127, 0, 0, 2).into(), false, false),
            (Ipv6Addr::LOCALHOST.into(), false, false),
            (Ipv4Addr::LOCALHOST.into(), true, true),
            (Ipv4Addr::UNSPECIFIED.into(), false, true),
            (Ipv6Addr::UNSPECIFIED.into(), false, true),
            (Ipv4Addr::new(192, 168, 1, 20).into(), false, true),
            ("2001:db8::1".parse().unwrap(), false, true),
        ];
        for (address, asked, needed) in cases {
            assert_eq!(token_required(address, asked), needed, "{address}, asked {asked}");
        }
    }

    #[test]
    fn browsers_connect_from_the_hosts_own_page_and_listed_origins_only() {
        let access =
            Access::new(Ipv4Addr::LOCALHOST.into(), None, &["http://localhost:3000/".into()]);
        let allow = |origin: Option<&str>, host: &str| {
            access.check_upgrade(&head(origin, host)) == Verdict::Allow
        };
        assert!(allow(None, "127.0.0.1:9000"), "no Origin: not a browser");
        assert!(allow(Some("http://127.0.0.1:9000"), "127.0.0.1:9000"));
        assert!(allow(Some("http://LOCALHOST:9000"), "localhost:9000"));
        assert!(allow(Some("http://[::1]:9000"), "[::1]:9000"));
        assert!(allow(Some("http://localhost:3000"), "127.0.0.1:9000"), "listed");
        assert!(!allow(Some("http://evil.example"), "127.0.0.1:9000"));
        assert!(!allow(Some("http://localhost:3001"), "127.0.0.1:9000"));
        assert!(
            !allow(Some("http://127.0.0.1:9001"), "127.0.0.1:9000"),
            "another port is another origin"
        );
        assert!(!allow(Some("null"), "127.0.0.1:9000"), "a sandboxed or file: page");
        // DNS rebinding: a foreign name resolved to 127.0.0.1 is not the host's own page.
        assert!(!allow(Some("http://evil.example:9000"), "evil.example:9000"));
    }

    #[test]
    fn beyond_loopback_the_own_origin_is_whatever_host_the_page_came_from() {
        let access = Access::new(Ipv4Addr::UNSPECIFIED.into(), Some("abc".into()), &[]);
        let mut request = head(Some("http://astro.example.org:9000"), "astro.example.org:9000");
        request.query_token = Some("abc".into());
        assert_eq!(access.check_upgrade(&request), Verdict::Allow);
        request.origin = Some("http://elsewhere.example".into());
        assert!(matches!(access.check_upgrade(&request), Verdict::Refuse(_)));
    }

    #[test]
    fn the_token_comes_in_the_url_a_header_or_the_pages_cookie() {
        let token = "0123456789abcdef0123456789abcdef".to_string();
        let access = Access::new(Ipv4Addr::LOCALHOST.into(), Some(token.clone()), &[]);
        let bare = head(None, "127.0.0.1:9000");
        assert!(
            matches!(access.check_page(&bare), Verdict::Refuse(r) if r.contains("requires a token"))
        );
        assert!(matches!(access.check_upgrade(&bare), Verdict::Refuse(_)));
        let query = RequestHead { query_token: Some(token.clone()), ..bare.clone() };
        let Verdict::AllowSettingCookie(cookie) = access.check_page(&query) else { panic!() };
        assert_eq!(
            cookie,
            format!("cvol-token-01234567={token}; Path=/; HttpOnly; SameSite=Strict")
        );
        assert_eq!(access.check_upgrade(&query), Verdict::Allow);
        let header = RequestHead { authorization: Some(format!("Bearer {token}")), ..bare.clone() };
        assert_eq!(access.check_upgrade(&header), Verdict::Allow);
        assert_eq!(access.check_page(&header), Verdict::Allow);
        let jar = RequestHead {
            cookie: Some(format!("other=1; cvol-token-01234567={token}")),
            ..bare.clone()
        };
        assert_eq!(access.check_page(&jar), Verdict::Allow);
        let wrong = RequestHead { query_token: Some("0123".into()), ..bare.clone() };
        assert_eq!(access.check_upgrade(&wrong), Verdict::Refuse("wrong token".into()));
        let wrong_cookie = RequestHead { cookie: Some("cvol-token-01234567=nope".into()), ..bare };
        assert!(matches!(access.check_page(&wrong_cookie), Verdict::Refuse(_)));
    }

    #[test]
    fn without_a_token_pages_are_open() {
        let access = Access::new(Ipv4Addr::LOCALHOST.into(), None, &[]);
        assert_eq!(access.check_page(&head(Some("http://evil.example"), "x")), Verdict::Allow);
    }

    #[test]
    fn tokens_are_random() {
        let (a, b) = (random_token().unwrap(), random_token().unwrap());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
    }
}
