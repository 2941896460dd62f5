//! Who may use a control surface: local only, the same user, and a token.
//!
//! The one mechanism for every control surface of the platform (today the supervisor's
//! control socket; the operations and studio surfaces use the same):
//!
//! - **local only**: a control surface listens on a Unix socket in the private runtime
//!   directory ([`crate::run_dir`]), or, when it must listen on TCP, on a loopback address
//!   unless told otherwise ([`check_local`]);
//! - **per user**: the peer of a Unix socket must be the same effective user
//!   ([`check_peer_user`], `SO_PEERCRED`);
//! - **token**: a per-run secret of 32 random bytes ([`Token`]), handed to the legitimate
//!   clients out of band (an environment variable, a 0600 file) and required on the first
//!   message; compared in constant time.

use std::io;
use std::net::IpAddr;
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;

/// The environment variable that carries a control token to a child process.
pub const TOKEN_ENV: &str = "OPROS_CONTROL_TOKEN";

/// Why a client of a control surface was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum AccessError {
    /// The peer is another user.
    #[error("refused a connection from uid {peer} (this process runs as uid {me})")]
    OtherUser {
        /// The peer's effective uid.
        peer: u32,
        /// Ours.
        me: u32,
    },
    /// The peer's credentials could not be read.
    #[error("cannot read the peer's credentials: {0}")]
    Credentials(String),
    /// The token is missing or wrong.
    #[error("refused a connection with a missing or wrong token")]
    Token,
    /// A listening address that is not loopback, without an explicit permission.
    #[error(
        "{0} is not a loopback address: a control surface listens on loopback only unless it is \
         told otherwise"
    )]
    NotLocal(IpAddr),
}

/// A control token: 32 random bytes, written as 64 hexadecimal digits.
#[derive(Clone, PartialEq, Eq)]
pub struct Token([u8; 32]);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(..)")
    }
}

impl Token {
    /// A new random token (from the kernel's `getrandom`).
    pub fn generate() -> io::Result<Token> {
        let mut b = [0u8; 32];
        let mut filled = 0;
        while filled < b.len() {
            // SAFETY: the pointer and length name the unfilled rest of `b`, which lives for the
            // whole call; getrandom writes at most that many bytes.
            let n =
                unsafe { libc::getrandom(b[filled..].as_mut_ptr().cast(), b.len() - filled, 0) };
            if n < 0 {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(e);
            }
            filled += n as usize;
        }
        Ok(Token(b))
    }

    /// The token's text form (64 hexadecimal digits).
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Whether `text` is this token (constant time in the token's length).
    pub fn matches(&self, text: &str) -> bool {
        let t = text.as_bytes();
        if t.len() != 64 {
            return false;
        }
        let hex = self.to_hex();
        let diff = hex
            .as_bytes()
            .iter()
            .zip(t)
            .fold(0u8, |acc, (a, b)| acc | (a ^ b));
        diff == 0
    }

    /// [`matches`](Self::matches) as a `Result`.
    pub fn check(&self, text: &str) -> Result<(), AccessError> {
        if self.matches(text) {
            Ok(())
        } else {
            Err(AccessError::Token)
        }
    }
}

/// The effective uid of the process at the other end of a Unix stream (`SO_PEERCRED`).
pub fn peer_uid(s: &UnixStream) -> io::Result<u32> {
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: `cred` and `len` are valid for writes of a `ucred` and a `socklen_t`; the file
    // descriptor is the stream's, open for the whole call.
    let r = unsafe {
        libc::getsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&mut cred as *mut libc::ucred).cast(),
            &mut len,
        )
    };
    if r != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(cred.uid)
}

/// Refuses a peer that is not this process' effective user.
pub fn check_peer_user(s: &UnixStream) -> Result<(), AccessError> {
    let peer = peer_uid(s).map_err(|e| AccessError::Credentials(e.to_string()))?;
    let me = crate::euid();
    if peer == me {
        Ok(())
    } else {
        Err(AccessError::OtherUser { peer, me })
    }
}

/// Refuses a TCP listening address that is not loopback unless `allow_remote` (an explicit
/// option of the surface's user).
pub fn check_local(addr: IpAddr, allow_remote: bool) -> Result<(), AccessError> {
    if addr.is_loopback() || allow_remote {
        Ok(())
    } else {
        Err(AccessError::NotLocal(addr))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_random_and_only_their_own_text_matches() {
        let a = Token::generate().unwrap();
        let b = Token::generate().unwrap();
        assert_ne!(a, b);
        let hex = a.to_hex();
        assert_eq!(hex.len(), 64);
        assert!(a.matches(&hex));
        assert!(a.check(&hex).is_ok());
        assert!(!a.matches(&b.to_hex()));
        assert!(!a.matches(""));
        assert!(!a.matches(&hex[..63]));
        assert_eq!(a.check("x"), Err(AccessError::Token));
        assert_eq!(format!("{a:?}"), "Token(..)");
    }

    #[test]
    fn the_peer_of_a_socket_pair_is_this_user() {
        let (x, _y) = UnixStream::pair().unwrap();
        assert_eq!(peer_uid(&x).unwrap(), crate::euid());
        assert!(check_peer_user(&x).is_ok());
    }

    #[test]
    fn only_loopback_is_local_unless_allowed() {
        assert!(check_local("127.0.0.1".parse().unwrap(), false).is_ok());
        assert!(check_local("::1".parse().unwrap(), false).is_ok());
        let e = check_local("10.0.0.1".parse().unwrap(), false).unwrap_err();
        assert!(e.to_string().contains("10.0.0.1 is not a loopback address"));
        assert!(check_local("10.0.0.1".parse().unwrap(), true).is_ok());
    }
}
