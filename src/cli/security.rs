//! TLS and the shared token on the command line: files and the environment only, never a
//! secret as an argument (it would show in `ps`).

use std::path::PathBuf;

use anyhow::Context;
use kinevo_master::TlsIdentity;
use kinevo_proto::auth::{ClientSecurity, Token};

/// For clients of a master: `kinevo worker`, `kinevo stats`.
#[derive(Debug, clap::Args)]
pub struct ClientArgs {
    /// CA certificate (PEM) that signed the master's: talk TLS (https://) to the master.
    #[arg(long, value_name = "FILE", env = "KINEVO_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
    /// Name to check the master's certificate against, when it is not the URL's host.
    #[arg(long, value_name = "NAME", requires = "tls_ca")]
    pub tls_domain: Option<String>,
    /// File holding the master's shared token (else $KINEVO_TOKEN, if set).
    #[arg(long, value_name = "FILE", env = "KINEVO_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
}

impl ClientArgs {
    pub fn security(&self) -> anyhow::Result<ClientSecurity> {
        let tls_ca = self
            .tls_ca
            .as_ref()
            .map(|f| {
                std::fs::read(f)
                    .with_context(|| format!("cannot read the CA certificate {}", f.display()))
            })
            .transpose()?;
        Ok(ClientSecurity {
            tls_ca,
            tls_domain: self.tls_domain.clone(),
            token: Token::from_file_or_env(self.token_file.as_deref())?,
        })
    }
}

/// For `kinevo master`.
#[derive(Debug, clap::Args)]
pub struct ServerArgs {
    /// Serve TLS with this certificate chain (PEM); needs --tls-key.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of --tls-cert.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Require this shared token (a file) from workers and monitors (else $KINEVO_TOKEN, if
    /// set). Health checks stay open.
    #[arg(long, value_name = "FILE", env = "KINEVO_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
}

impl ServerArgs {
    pub fn tls(&self) -> anyhow::Result<Option<TlsIdentity>> {
        let (Some(cert), Some(key)) = (&self.tls_cert, &self.tls_key) else {
            return Ok(None);
        };
        let read = |f: &PathBuf, what: &str| {
            std::fs::read(f).with_context(|| format!("cannot read the TLS {what} {}", f.display()))
        };
        Ok(Some(TlsIdentity {
            cert_pem: read(cert, "certificate")?,
            key_pem: read(key, "key")?,
        }))
    }

    pub fn token(&self) -> anyhow::Result<Option<Token>> {
        Ok(Token::from_file_or_env(self.token_file.as_deref())?)
    }
}
