//! `opros certs`: a CA and one certificate per host for TLS between hosts (`opros run --certs`).
//!
//! `opros certs --out DIR HOST...` writes, in `DIR`:
//!
//! - `ca.pem` and `ca.key` (the application's CA, ECDSA P-256, ten years), made once: an
//!   existing `ca.key` is reused (with the same `--ca-name`), so hosts can be added later;
//! - for every `HOST`: `HOST.pem` and `HOST.key` (ECDSA P-256, 825 days), subject CN = `HOST`
//!   exactly as the application profile writes the node's `host` (it is the host's identity in
//!   the access control), subject alternative name `IP:HOST` when it is an address, else
//!   `DNS:HOST` (what a connecting peer checks), usable as TLS server and client.
//!
//! Keys are written 0600 and never through a symbolic link. Copy `ca.pem`, `HOST.pem` and
//! `HOST.key` to each host; keep `ca.key` off the robot. The same can be done with `openssl`
//! (`SECURITY.md` has the recipe). Uses `rcgen`.

use std::net::IpAddr;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, SanType,
};

/// Options of `opros certs`.
#[derive(Debug, Clone, clap::Args)]
pub struct CertsArgs {
    /// Where to write the files (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The CA's common name.
    #[arg(long, default_value = "opros CA")]
    pub ca_name: String,
    /// The hosts, as the application profile writes them (`<node host="...">`).
    #[arg(required = true, value_name = "HOST")]
    pub hosts: Vec<String>,
}

/// Why `opros certs` failed.
#[derive(Debug, thiserror::Error)]
pub enum CertsError {
    /// A file could not be read or written.
    #[error("cannot {what} {}", path.display())]
    File {
        /// What was tried.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A host name cannot be a certificate name.
    #[error("host {0:?} cannot name a certificate (use the host's address or DNS name)")]
    BadHost(String),
    /// rcgen refused.
    #[error("cannot make {what}: {source}")]
    Rcgen {
        /// The certificate or key.
        what: String,
        /// rcgen's reason.
        #[source]
        source: rcgen::Error,
    },
}

fn rc(what: impl Into<String>) -> impl FnOnce(rcgen::Error) -> CertsError {
    let what = what.into();
    move |source| CertsError::Rcgen { what, source }
}

/// Today and a date `days` from today, as (year, month, day), from the system clock.
fn date_in(days: i64) -> (i32, u8, u8) {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    civil_from_days(now.div_euclid(86_400) + days)
}

/// The proleptic Gregorian date of a day count from 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i32, u8, u8) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let y = (yoe + era * 400 + i64::from(m <= 2)) as i32;
    (y, m, d)
}

fn validity(p: &mut CertificateParams, days: i64) {
    let (y, m, d) = date_in(-1);
    p.not_before = rcgen::date_time_ymd(y, m, d);
    let (y, m, d) = date_in(days);
    p.not_after = rcgen::date_time_ymd(y, m, d);
}

fn ca_params(name: &str) -> CertificateParams {
    let mut p = CertificateParams::default();
    p.distinguished_name.push(DnType::CommonName, name);
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    validity(&mut p, 3650);
    p
}

fn host_params(host: &str) -> Result<CertificateParams, CertsError> {
    let ok = !host.is_empty()
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | ':' | '_'));
    if !ok {
        return Err(CertsError::BadHost(host.to_string()));
    }
    let mut p = CertificateParams::default();
    p.distinguished_name.push(DnType::CommonName, host);
    p.subject_alt_names = vec![match host.parse::<IpAddr>() {
        Ok(ip) => SanType::IpAddress(ip),
        Err(_) => SanType::DnsName(
            host.to_string()
                .try_into()
                .map_err(|_| CertsError::BadHost(host.to_string()))?,
        ),
    }];
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    validity(&mut p, 825);
    Ok(p)
}

fn write(path: &Path, text: &str) -> Result<(), CertsError> {
    rundir::write_private(path, text.as_bytes()).map_err(|source| CertsError::File {
        what: "write",
        path: path.to_owned(),
        source,
    })
}

/// Runs `opros certs`: prints each file written.
pub fn run(args: CertsArgs) -> Result<(), CertsError> {
    std::fs::create_dir_all(&args.out).map_err(|source| CertsError::File {
        what: "create",
        path: args.out.clone(),
        source,
    })?;
    let ca_key_path = args.out.join("ca.key");
    let ca_pem_path = args.out.join("ca.pem");
    let params = ca_params(&args.ca_name);
    let ca_key = if ca_key_path.exists() && ca_pem_path.exists() {
        let text = std::fs::read_to_string(&ca_key_path).map_err(|source| CertsError::File {
            what: "read",
            path: ca_key_path.clone(),
            source,
        })?;
        let key = KeyPair::from_pem(&text).map_err(rc(ca_key_path.display().to_string()))?;
        println!("opros: reusing the CA in {}", ca_pem_path.display());
        key
    } else {
        let key = KeyPair::generate().map_err(rc("the CA key"))?;
        let cert = params.self_signed(&key).map_err(rc("the CA certificate"))?;
        write(&ca_key_path, &key.serialize_pem())?;
        write(&ca_pem_path, &cert.pem())?;
        println!(
            "opros: wrote {} and {}",
            ca_pem_path.display(),
            ca_key_path.display()
        );
        key
    };
    let issuer = Issuer::new(params, ca_key);
    for host in &args.hosts {
        let p = host_params(host)?;
        let key = KeyPair::generate().map_err(rc(format!("the key of {host}")))?;
        let cert = p
            .signed_by(&key, &issuer)
            .map_err(rc(format!("the certificate of {host}")))?;
        let (pem, keyf) = (
            args.out.join(format!("{host}.pem")),
            args.out.join(format!("{host}.key")),
        );
        write(&keyf, &key.serialize_pem())?;
        write(&pem, &cert.pem())?;
        println!("opros: wrote {} and {}", pem.display(), keyf.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn day_counts_become_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_723), (2024, 1, 1));
        assert_eq!(civil_from_days(19_782), (2024, 2, 29));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
    }

    #[test]
    fn hosts_name_their_certificates_and_odd_names_are_refused() {
        assert!(host_params("10.77.0.1").is_ok());
        assert!(host_params("robot-1.local").is_ok());
        for bad in ["", "a b", "x/y", "a\"b"] {
            assert!(
                matches!(host_params(bad), Err(CertsError::BadHost(_))),
                "{bad}"
            );
        }
    }
}
