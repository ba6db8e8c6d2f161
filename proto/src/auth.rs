//! The shared token that workers and monitors present to a master that asks for one: sent as
//! `authorization: Bearer TOKEN` metadata on every call. Read from a file or the environment,
//! never from the command line, where `ps` would show it.

use std::path::Path;

use sha2::{Digest, Sha256};
use tonic::metadata::MetadataValue;
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// The environment variable holding the token itself.
pub const TOKEN_ENV: &str = "KINEVO_TOKEN";

/// A shared secret. Its `Debug` shows no secret.
#[derive(Clone)]
pub struct Token(String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(…)")
    }
}

/// Why no token could be read.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    #[error("cannot read the token file {path}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("the token {0} is empty: put the shared token in it")]
    Empty(String),
    #[error(
        "the token {0} holds characters that cannot be sent as gRPC metadata: use printable ASCII"
    )]
    NotAscii(String),
}

impl Token {
    /// The token from `file` (surrounding whitespace ignored), else from `$KINEVO_TOKEN`, else
    /// none.
    pub fn from_file_or_env(file: Option<&Path>) -> Result<Option<Token>, TokenError> {
        if let Some(path) = file {
            let text = std::fs::read_to_string(path).map_err(|source| TokenError::Read {
                path: path.display().to_string(),
                source,
            })?;
            return Token::new(text.trim(), &format!("file {}", path.display())).map(Some);
        }
        match std::env::var(TOKEN_ENV) {
            Ok(value) => Token::new(value.trim(), &format!("in ${TOKEN_ENV}")).map(Some),
            Err(_) => Ok(None),
        }
    }

    fn new(value: &str, origin: &str) -> Result<Token, TokenError> {
        if value.is_empty() {
            return Err(TokenError::Empty(origin.to_owned()));
        }
        if !value.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(TokenError::NotAscii(origin.to_owned()));
        }
        Ok(Token(value.to_owned()))
    }

    /// A token given directly (tests, embedding).
    pub fn from_secret(value: &str) -> Result<Token, TokenError> {
        Token::new(value, "given")
    }

    /// Checks a request's `authorization` metadata.
    pub fn check<T>(&self, request: &Request<T>) -> Result<(), Status> {
        let Some(value) = request.metadata().get("authorization") else {
            return Err(Status::unauthenticated(
                "this master needs a token: give the worker or monitor --token-file FILE or $KINEVO_TOKEN",
            ));
        };
        let presented = value
            .to_str()
            .unwrap_or("")
            .strip_prefix("Bearer ")
            .unwrap_or("");
        // Compare digests, so the time taken says nothing about how much of the token matched.
        if Sha256::digest(presented.as_bytes()) != Sha256::digest(self.0.as_bytes()) {
            return Err(Status::unauthenticated(
                "wrong token: use the master's shared token",
            ));
        }
        Ok(())
    }
}

/// Client side: attaches the token, if any, to every call.
#[derive(Clone, Debug, Default)]
pub struct AttachToken(Option<MetadataValue<tonic::metadata::Ascii>>);

impl AttachToken {
    pub fn new(token: Option<&Token>) -> Self {
        AttachToken(token.map(|t| {
            format!("Bearer {}", t.0)
                .parse()
                .expect("a token is printable ASCII, checked when it was read")
        }))
    }
}

impl Interceptor for AttachToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.0 {
            request
                .metadata_mut()
                .insert("authorization", value.clone());
        }
        Ok(request)
    }
}

/// Server side: refuses calls without the right token (or lets all through when none is set).
#[derive(Clone, Debug)]
pub struct RequireToken(pub Option<Token>);

impl Interceptor for RequireToken {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(token) = &self.0 {
            token.check(&request)?;
        }
        Ok(request)
    }
}

/// Why a client cannot make an endpoint for a master's address.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    #[error("invalid master address {url:?}: use http://HOST:PORT (https:// with --tls-ca)")]
    InvalidAddress { url: String },
    #[error("TLS settings for {url}: {source}")]
    Tls {
        url: String,
        source: tonic::transport::Error,
    },
    #[error("{url} uses TLS: give the CA that signed its certificate with --tls-ca FILE")]
    NoCa { url: String },
}

/// How a client (worker, `kinevo stats`) reaches a master that may use TLS and a token.
#[derive(Clone, Debug, Default)]
pub struct ClientSecurity {
    /// PEM of the CA that signed the master's certificate; with it, the client speaks TLS.
    pub tls_ca: Option<Vec<u8>>,
    /// The name to check the master's certificate against, when it is not the URL's host.
    pub tls_domain: Option<String>,
    pub token: Option<Token>,
}

impl ClientSecurity {
    /// An endpoint for `url` (`http://…`, or `https://…` with a CA).
    pub fn endpoint(&self, url: &str) -> Result<tonic::transport::Endpoint, EndpointError> {
        let invalid = || EndpointError::InvalidAddress {
            url: url.to_owned(),
        };
        let mut endpoint =
            tonic::transport::Endpoint::from_shared(url.to_owned()).map_err(|_| invalid())?;
        // `from_shared` takes any URI, "notaurl" and "host:50051" included, and a client would
        // then retry an address it can never reach: only http(s)://HOST[:PORT] names a master.
        let uri = endpoint.uri();
        if !matches!(uri.scheme_str(), Some("http" | "https"))
            || uri.host().is_none_or(str::is_empty)
        {
            return Err(invalid());
        }
        match (&self.tls_ca, url.starts_with("https://")) {
            (Some(ca), _) => {
                let mut tls = tonic::transport::ClientTlsConfig::new()
                    .ca_certificate(tonic::transport::Certificate::from_pem(ca));
                if let Some(domain) = &self.tls_domain {
                    tls = tls.domain_name(domain.clone());
                }
                endpoint = endpoint
                    .tls_config(tls)
                    .map_err(|source| EndpointError::Tls {
                        url: url.to_owned(),
                        source,
                    })?;
            }
            (None, true) => {
                return Err(EndpointError::NoCa {
                    url: url.to_owned(),
                });
            }
            (None, false) => {}
        }
        Ok(endpoint)
    }

    /// The interceptor that attaches the token.
    pub fn interceptor(&self) -> AttachToken {
        AttachToken::new(self.token.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_http_or_https_url_with_a_host_names_a_master() {
        let client = ClientSecurity::default();
        for bad in [
            "notaurl",
            "localhost:50051",
            "ftp://host:1",
            "http://",
            "/path",
        ] {
            assert!(
                matches!(
                    client.endpoint(bad),
                    Err(EndpointError::InvalidAddress { .. })
                ),
                "{bad}"
            );
        }
        for good in [
            "http://head-node:50051",
            "http://127.0.0.1:1",
            "http://[::1]:50051",
        ] {
            assert!(client.endpoint(good).is_ok(), "{good}");
        }
    }

    #[test]
    fn a_token_file_is_trimmed_and_an_empty_or_missing_one_is_an_error() {
        let dir = std::env::temp_dir().join(format!("kinevo-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("token");
        std::fs::write(&file, "  abc-123\n").unwrap();
        let token = Token::from_file_or_env(Some(&file)).unwrap().unwrap();
        assert_eq!(token.0, "abc-123");
        assert_eq!(format!("{token:?}"), "Token(…)", "Debug shows no secret");
        std::fs::write(&file, "\n").unwrap();
        assert!(matches!(
            Token::from_file_or_env(Some(&file)),
            Err(TokenError::Empty(_))
        ));
        std::fs::write(&file, "two words").unwrap();
        assert!(matches!(
            Token::from_file_or_env(Some(&file)),
            Err(TokenError::NotAscii(_))
        ));
        let missing = Token::from_file_or_env(Some(&dir.join("missing"))).unwrap_err();
        assert!(missing.to_string().contains("cannot read the token file"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
