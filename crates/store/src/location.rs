//! Where a unit of files lives: a local directory, or a prefix of an object store named by a
//! URI (`s3://bucket/prefix`).
//!
//! # Design
//!
//! A local directory keeps Tessera's own durable write path ([`crate::AtomicFile`]: temp
//! file, `fsync`, rename, directory `fsync`), because object_store's local backend renames
//! without the `fsync`s a crash-safe commit needs. An object store needs none of that: an
//! object becomes visible whole when its upload completes, and `PutMode::Create`
//! (put-if-absent, `If-None-Match: *` on S3) is the one primitive a commit point needs. So a
//! [`Location`] is either a path, handled as before, or a [`Remote`] prefix, reached through
//! the `object_store` crate behind a small blocking facade (one process-wide tokio runtime
//! with one worker thread; Tessera's stages are synchronous).
//!
//! Credentials and endpoints come from the environment, as object_store reads them
//! (`AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_REGION`, `AWS_ENDPOINT`,
//! `AWS_ALLOW_HTTP`, …). Requests are retried for up to 30 s (backoff 200 ms → 5 s, with
//! object_store's jitter: ten retries alone passed in under 2 s of a server being down), so a
//! server restarted mid-commit is ridden out, and an unreachable one fails after 30 s; a conditional upload whose answer was lost
//! and that finds the object on its retry reads it back: the same bytes are its own write.
//! Only S3 is built in (`gs://` and `az://` are object_store features left off for their
//! build time, and refused with [`LocationError::Unsupported`]).

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use bytes::Bytes;
use object_store::aws::AmazonS3Builder;
use object_store::path::Path as ObjectPath;
use object_store::{
    BackoffConfig, ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload, RetryConfig,
};
use tessera_core::{Domain, ErrorDomain};

/// Where a unit of files lives.
#[derive(Debug, Clone)]
pub enum Location {
    /// A local directory.
    Local(PathBuf),
    /// A prefix of an object store.
    Remote(Remote),
}

/// Why a location could not be parsed or opened.
#[derive(Debug, thiserror::Error)]
pub enum LocationError {
    /// The URI's scheme is not one Tessera is built with.
    #[error("{input}: the scheme {scheme}:// is not supported (supported: a path, file://, s3://)")]
    Unsupported {
        /// The location as given.
        input: String,
        /// Its scheme.
        scheme: String,
    },
    /// The URI names no bucket, or is not a valid URI.
    #[error("{input}: {problem}")]
    Invalid {
        /// The location as given.
        input: String,
        /// What is wrong.
        problem: String,
    },
    /// The object store client could not be built (e.g. an invalid option in the environment).
    #[error("{input}: {source}")]
    Client {
        /// The location as given.
        input: String,
        /// object_store's error (boxed: it is large).
        source: Box<object_store::Error>,
    },
}

impl ErrorDomain for LocationError {
    fn domain(&self) -> Domain {
        Domain::User
    }
}

/// Why an operation on a [`Remote`] failed.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// The object exists with other contents: committed files are never overwritten.
    #[error("{0} already exists; committed files are never overwritten")]
    Exists(String),
    /// The store refused or failed the request (after its retries).
    #[error("{action} {url}: {source}")]
    Store {
        /// What was being done (`"reading"`, `"writing"`, …).
        action: &'static str,
        /// The object.
        url: String,
        /// object_store's error (boxed: it is large).
        source: Box<object_store::Error>,
    },
}

impl ErrorDomain for RemoteError {
    fn domain(&self) -> Domain {
        Domain::External
    }
}

impl Location {
    /// A path, a `file://` URI (a path) or an `s3://bucket/prefix` URI.
    pub fn parse(input: &str) -> Result<Self, LocationError> {
        let Some((scheme, rest)) = input.split_once("://") else {
            return Ok(Location::Local(PathBuf::from(input)));
        };
        match scheme {
            "file" => Ok(Location::Local(PathBuf::from(rest))),
            "s3" | "s3a" => Remote::s3(input, rest).map(Location::Remote),
            _ => Err(LocationError::Unsupported { input: input.to_owned(), scheme: scheme.to_owned() }),
        }
    }

    /// [`Self::parse`] of a path given on the command line (or in a config), which may hold
    /// a URI.
    pub fn of_path(path: &Path) -> Result<Self, LocationError> {
        match path.to_str() {
            Some(s) if s.contains("://") => Self::parse(s),
            _ => Ok(Location::Local(path.to_owned())),
        }
    }

    /// The directory, if this is a local one.
    pub fn as_local(&self) -> Option<&Path> {
        match self {
            Location::Local(p) => Some(p),
            Location::Remote(_) => None,
        }
    }
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Local(p) => write!(f, "{}", p.display()),
            Location::Remote(r) => f.write_str(&r.url),
        }
    }
}

/// A prefix of an object store: what a directory is locally.
#[derive(Clone)]
pub struct Remote {
    url: String,
    store: Arc<dyn ObjectStore>,
    prefix: ObjectPath,
}

impl std::fmt::Debug for Remote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Remote").field("url", &self.url).finish()
    }
}

/// The retry policy of every request (see the module docs).
fn retry() -> RetryConfig {
    RetryConfig {
        backoff: BackoffConfig {
            init_backoff: Duration::from_millis(200),
            max_backoff: Duration::from_secs(5),
            base: 2.0,
        },
        max_retries: 100,
        retry_timeout: Duration::from_secs(30),
    }
}

/// The runtime every blocking call runs on.
fn runtime() -> &'static tokio::runtime::Runtime {
    static RT: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RT.get_or_init(|| {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("tessera-object-store")
            .enable_all()
            .build()
            .expect("a tokio runtime starts (threads and an epoll instance)")
    })
}

impl Remote {
    fn s3(input: &str, rest: &str) -> Result<Self, LocationError> {
        let invalid =
            |problem: &str| LocationError::Invalid { input: input.to_owned(), problem: problem.to_owned() };
        let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
        if bucket.is_empty() {
            return Err(invalid("no bucket: expected s3://BUCKET/PREFIX"));
        }
        let prefix = prefix.trim_end_matches('/');
        if prefix.split('/').any(|p| p == "." || p == "..") || prefix.contains("//") {
            return Err(invalid("the prefix has an empty, '.' or '..' part"));
        }
        let store =
            AmazonS3Builder::from_env().with_bucket_name(bucket).with_retry(retry()).build().map_err(
                |source| LocationError::Client { input: input.to_owned(), source: Box::new(source) },
            )?;
        let url =
            if prefix.is_empty() { format!("s3://{bucket}") } else { format!("s3://{bucket}/{prefix}") };
        Ok(Self { url, store: Arc::new(store), prefix: ObjectPath::from(prefix) })
    }

    /// The location's URI (`s3://bucket/prefix`, no trailing slash).
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The URI of `name` in this prefix.
    pub fn url_of(&self, name: &str) -> String {
        format!("{}/{name}", self.url)
    }

    fn path(&self, name: &str) -> ObjectPath {
        self.prefix.clone().join(name)
    }

    /// The object `name`, or `None` if there is none.
    pub fn get(&self, name: &str) -> Result<Option<Bytes>, RemoteError> {
        let path = self.path(name);
        let fail = |source| RemoteError::Store {
            action: "reading",
            url: self.url_of(name),
            source: Box::new(source),
        };
        runtime().block_on(async {
            match self.store.get(&path).await {
                Ok(r) => r.bytes().await.map(Some).map_err(fail),
                Err(object_store::Error::NotFound { .. }) => Ok(None),
                Err(e) => Err(fail(e)),
            }
        })
    }

    /// Whether the object `name` exists.
    pub fn exists(&self, name: &str) -> Result<bool, RemoteError> {
        let path = self.path(name);
        runtime().block_on(async {
            match self.store.head(&path).await {
                Ok(_) => Ok(true),
                Err(object_store::Error::NotFound { .. }) => Ok(false),
                Err(source) => Err(RemoteError::Store {
                    action: "looking up",
                    url: self.url_of(name),
                    source: Box::new(source),
                }),
            }
        })
    }

    /// Writes `name` if it does not exist (put-if-absent). An object already there with the
    /// same bytes is this write (a retry whose first answer was lost) or an identical one:
    /// `Ok`. With other bytes: [`RemoteError::Exists`].
    pub fn put_new(&self, name: &str, bytes: Bytes) -> Result<(), RemoteError> {
        let path = self.path(name);
        let opts = PutOptions { mode: PutMode::Create, ..Default::default() };
        let put = runtime().block_on(self.store.put_opts(&path, PutPayload::from_bytes(bytes.clone()), opts));
        match put {
            Ok(_) => Ok(()),
            Err(object_store::Error::AlreadyExists { .. }) => match self.get(name)? {
                Some(there) if there == bytes => Ok(()),
                _ => Err(RemoteError::Exists(self.url_of(name))),
            },
            Err(source) => Err(RemoteError::Store {
                action: "writing",
                url: self.url_of(name),
                source: Box::new(source),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_and_uris_parse_to_what_they_name() {
        assert!(
            matches!(Location::parse("batches").unwrap(), Location::Local(p) if p == Path::new("batches"))
        );
        assert!(matches!(Location::parse("/abs/b").unwrap(), Location::Local(p) if p == Path::new("/abs/b")));
        assert!(
            matches!(Location::parse("file:///abs/b").unwrap(), Location::Local(p) if p == Path::new("/abs/b"))
        );
        let Location::Remote(r) = Location::parse("s3://bucket/some/prefix/").unwrap() else {
            panic!("remote")
        };
        assert_eq!(r.url(), "s3://bucket/some/prefix");
        assert_eq!(r.url_of("it1.parquet"), "s3://bucket/some/prefix/it1.parquet");
        assert_eq!(r.path("it1.parquet").as_ref(), "some/prefix/it1.parquet");
        let Location::Remote(root) = Location::parse("s3://bucket").unwrap() else { panic!("remote") };
        assert_eq!((root.url(), root.path("x").as_ref()), ("s3://bucket", "x"));
        assert_eq!(Location::of_path(Path::new("s3://bucket/p")).unwrap().to_string(), "s3://bucket/p");
    }

    #[test]
    fn bad_locations_are_refused_naming_them() {
        let err = |s: &str| Location::parse(s).unwrap_err().to_string();
        assert_eq!(
            err("gs://bucket/p"),
            "gs://bucket/p: the scheme gs:// is not supported (supported: a path, file://, s3://)"
        );
        assert_eq!(err("s3:///p"), "s3:///p: no bucket: expected s3://BUCKET/PREFIX");
        assert!(err("s3://b/a/../c").contains("'..'"));
        assert!(err("s3://b/a//c").contains("empty"));
    }
}
