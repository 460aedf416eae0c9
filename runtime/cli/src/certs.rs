//! `runtime certs`: a certificate authority and one certificate per host, for TLS with mutual
//! authentication between hosts.
//!
//! Each host's certificate carries the host's name as its common name: that is the identity
//! zenoh's access control checks (only the topology's hosts may join; `security.publishers`
//! limits who may publish a topic). Subject alternative names list the host's name and the
//! addresses of its endpoints, so that name checks work too. Keys are ECDSA P-384 (rcgen's
//! default, pure Rust on `ring`, the provider zenoh's TLS uses), written as PKCS#8 PEM with
//! mode 0600.

use std::path::Path;

use anyhow::{Context as _, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose as Eku, IsCa, Issuer,
    KeyPair, KeyUsagePurpose as Ku,
};

/// Writes `ca.pem` (and `ca.key`) and, per host, `<host>.pem` and `<host>.key` into `out`.
/// `names` are extra subject alternative names per host (addresses), by host name.
pub fn make(out: &Path, hosts: &[(String, Vec<String>)]) -> anyhow::Result<()> {
    if hosts.is_empty() {
        bail!("no hosts: name them with --hosts or give a topology with --topology");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let ca_key = KeyPair::generate()?;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.distinguished_name
        .push(DnType::CommonName, "runtime certificate authority");
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.key_usages = vec![Ku::KeyCertSign, Ku::CrlSign, Ku::DigitalSignature];
    let ca_cert = ca.self_signed(&ca_key)?;
    write(out, "ca.pem", &ca_cert.pem(), false)?;
    write(out, "ca.key", &ca_key.serialize_pem(), true)?;
    let issuer = Issuer::new(ca, ca_key);
    for (host, names) in hosts {
        let key = KeyPair::generate()?;
        let mut sans = vec![host.clone()];
        sans.extend(names.iter().cloned());
        sans.dedup();
        let mut params = CertificateParams::new(sans)?;
        params.distinguished_name.push(DnType::CommonName, host);
        params.key_usages = vec![Ku::DigitalSignature];
        params.extended_key_usages = vec![Eku::ServerAuth, Eku::ClientAuth];
        params.use_authority_key_identifier_extension = true;
        let cert = params.signed_by(&key, &issuer)?;
        write(out, &format!("{host}.pem"), &cert.pem(), false)?;
        write(out, &format!("{host}.key"), &key.serialize_pem(), true)?;
    }
    println!(
        "wrote a certificate authority and {} host certificate(s) to {}",
        hosts.len(),
        out.display()
    );
    println!("copy ca.pem, <host>.pem and <host>.key to each host; keep ca.key off the robots");
    Ok(())
}

fn write(dir: &Path, name: &str, text: &str, secret: bool) -> anyhow::Result<()> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let path = dir.join(name);
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    if secret {
        options.mode(0o600);
    }
    let mut f = options
        .open(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    f.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The address part of an endpoint (`10.0.0.1` in `tls/10.0.0.1:7447`).
pub fn endpoint_address(endpoint: &str) -> Option<String> {
    let rest = endpoint.split_once('/')?.1;
    let rest = rest.split('#').next()?;
    let (addr, _) = rest.rsplit_once(':')?;
    Some(
        addr.trim_start_matches('[')
            .trim_end_matches(']')
            .to_owned(),
    )
}
