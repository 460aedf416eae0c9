//! Keys that sign weights: Ed25519 (on `ring`, already the crypto provider of the TLS between
//! hosts), stored as standard PEM so that `openssl pkey` reads them too.
//!
//! - `weights.key`: the private key, PKCS#8 (`PRIVATE KEY`), for the trainer or the person
//!   who pushes weights (`runtime swap --sign`); mode 0600.
//! - `weights.pub`: the public key, SubjectPublicKeyInfo (`PUBLIC KEY`), named by the policy's
//!   `trusted_key` parameter. A policy with a trusted key refuses unsigned offers.

use std::path::Path;

use ring::signature::{ED25519, Ed25519KeyPair, KeyPair, UnparsedPublicKey};

/// DER prefix of an Ed25519 SubjectPublicKeyInfo (RFC 8410); the 32 key bytes follow.
const SPKI_PREFIX: [u8; 12] = [
    0x30, 0x2a, 0x30, 0x05, 0x06, 0x03, 0x2b, 0x65, 0x70, 0x03, 0x21, 0x00,
];

/// A key problem.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a key of the expected kind.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        problem: String,
    },
}

/// A private key that signs offers.
pub struct SigningKey {
    pair: Ed25519KeyPair,
}

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(ed25519)")
    }
}

impl SigningKey {
    /// Reads a PKCS#8 PEM file.
    pub fn read(path: &Path) -> Result<Self, KeyError> {
        let text = read(path)?;
        Self::from_pem(&text).map_err(|problem| KeyError::Invalid {
            path: path.display().to_string(),
            problem,
        })
    }

    /// Parses a PKCS#8 PEM text.
    pub fn from_pem(text: &str) -> Result<Self, String> {
        let pem = pem::parse(text).map_err(|e| format!("not PEM: {e}"))?;
        if pem.tag() != "PRIVATE KEY" {
            return Err(format!("a `{}`, expected a `PRIVATE KEY`", pem.tag()));
        }
        let pair = Ed25519KeyPair::from_pkcs8_maybe_unchecked(pem.contents())
            .map_err(|e| format!("not an Ed25519 private key: {e}"))?;
        Ok(Self { pair })
    }

    /// Signs `message`.
    pub fn sign(&self, message: &[u8]) -> Vec<u8> {
        self.pair.sign(message).as_ref().to_vec()
    }

    /// Its public half.
    pub fn public(&self) -> TrustedKey {
        let mut raw = [0u8; 32];
        raw.copy_from_slice(self.pair.public_key().as_ref());
        TrustedKey {
            raw,
            name: "the signing key".into(),
        }
    }
}

/// A public key whose signatures an actor accepts.
#[derive(Clone, Debug, PartialEq)]
pub struct TrustedKey {
    raw: [u8; 32],
    name: String,
}

impl TrustedKey {
    /// Reads a SubjectPublicKeyInfo PEM file.
    pub fn read(path: &Path) -> Result<Self, KeyError> {
        let text = read(path)?;
        let invalid = |problem: String| KeyError::Invalid {
            path: path.display().to_string(),
            problem,
        };
        let pem = pem::parse(&text).map_err(|e| invalid(format!("not PEM: {e}")))?;
        if pem.tag() != "PUBLIC KEY" {
            return Err(invalid(format!(
                "a `{}`, expected a `PUBLIC KEY`",
                pem.tag()
            )));
        }
        let der = pem.contents();
        if der.len() != SPKI_PREFIX.len() + 32 || der[..SPKI_PREFIX.len()] != SPKI_PREFIX {
            return Err(invalid("not an Ed25519 public key".into()));
        }
        let mut raw = [0u8; 32];
        raw.copy_from_slice(&der[SPKI_PREFIX.len()..]);
        Ok(Self {
            raw,
            name: path.display().to_string(),
        })
    }

    /// Where it came from, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether `signature` is this key's over `message`.
    pub fn verify(&self, message: &[u8], signature: &[u8]) -> bool {
        UnparsedPublicKey::new(&ED25519, &self.raw)
            .verify(message, signature)
            .is_ok()
    }

    /// The PEM text.
    pub fn to_pem(&self) -> String {
        let mut der = SPKI_PREFIX.to_vec();
        der.extend_from_slice(&self.raw);
        pem::encode(&pem::Pem::new("PUBLIC KEY", der))
    }
}

/// Makes a new key pair; returns (private PEM, public PEM).
pub fn generate() -> Result<(String, String), String> {
    let rng = ring::rand::SystemRandom::new();
    let pkcs8 = Ed25519KeyPair::generate_pkcs8(&rng).map_err(|e| format!("key generation: {e}"))?;
    let private = pem::encode(&pem::Pem::new("PRIVATE KEY", pkcs8.as_ref().to_vec()));
    let public = SigningKey::from_pem(&private)?.public().to_pem();
    Ok((private, public))
}

/// Writes `weights.key` (mode 0600) and `weights.pub` into `dir`; returns their paths.
pub fn write_pair(dir: &Path) -> Result<(std::path::PathBuf, std::path::PathBuf), KeyError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| KeyError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let (private, public) = generate().map_err(|problem| KeyError::Invalid {
        path: dir.display().to_string(),
        problem,
    })?;
    let key = dir.join("weights.key");
    let pubkey = dir.join("weights.pub");
    {
        use std::io::Write;
        let mut opts = std::fs::OpenOptions::new();
        opts.write(true).create(true).truncate(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut opts, 0o600);
        let mut f = opts.open(&key).map_err(io(&key))?;
        f.write_all(private.as_bytes()).map_err(io(&key))?;
    }
    std::fs::write(&pubkey, public).map_err(io(&pubkey))?;
    Ok((key, pubkey))
}

fn read(path: &Path) -> Result<String, KeyError> {
    std::fs::read_to_string(path).map_err(|source| KeyError::Io {
        path: path.display().to_string(),
        source,
    })
}
