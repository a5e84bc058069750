//! The published openpifpaf checkpoints by name (the `CHECKPOINT_URLS` of openpifpaf 0.13.11's
//! plugins), downloaded once into torch hub's cache directory — the one openpifpaf uses, so a
//! checkpoint either tool fetched serves both — and checked against the SHA-256 prefix in the
//! file name, as `torch.hub.load_state_dict_from_url(check_hash=True)` does.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// A published checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Published {
    /// openpifpaf's name for it (`--checkpoint NAME`).
    pub name: &'static str,
    /// Where openpifpaf downloads it from.
    pub url: &'static str,
}

const TORCHHUB: &str = "http://github.com/openpifpaf/torchhub/releases/download";
const VITA: &str = "http://github.com/vita-epfl/openpifpaf-torchhub/releases/download";
const ASSETS: &str = "http://github.com/DuncanZauss/openpifpaf_assets/releases/download";

macro_rules! published {
    ($($name:literal => $base:ident, $path:literal;)*) => {
        /// The checkpoints openpifpaf 0.13.11 publishes (its plugins' `CHECKPOINT_URLS`).
        pub const PUBLISHED: &[Published] = &[$(Published { name: $name, url: concat!("{", stringify!($base), "}/", $path) }),*];
    };
}

published! {
    "shufflenetv2k16" => TORCHHUB, "v0.13/shufflenetv2k16-210820-232500-cocokp-slurm726069-edge513-o10s-7189450a.pkl";
    "shufflenetv2k30" => TORCHHUB, "v0.13/shufflenetv2k30-210821-003923-cocokp-slurm726072-edge513-o10s-5fe1c400.pkl";
    "resnet50" => TORCHHUB, "v0.13/resnet50-210830-150728-cocokp-slurm728641-edge513-o10s-ecd30da4.pkl";
    "shufflenetv2k16-withdense" => VITA, "v0.12b4/shufflenetv2k16-210221-131426-cocokp-o10s-627d901e.pkl";
    "resnet50-crowdpose" => VITA, "v0.12a7/resnet50-201005-100758-crowdpose-d978a89f.pkl";
    "shufflenetv2k16-apollo-24" => ASSETS, "v0.1.0/shufflenetv2k16-201113-135121-apollo.pkl.epoch290";
    "shufflenetv2k16-apollo-66" => ASSETS, "v0.1.0/sk16_apollo_66kp.pkl";
    "shufflenetv2k30-apollo-66" => ASSETS, "v0.1.0/sk30_apollo_66kp.pkl";
    "shufflenetv2k30-animalpose" => VITA, "v0.12.9/shufflenetv2k30-210511-120906-animal.pkl.epoch400";
    "shufflenetv2k16-wholebody" => ASSETS, "v0.1.0/sk16_wholebody.pkl";
    "shufflenetv2k30-wholebody" => ASSETS, "v0.1.0/sk30_wholebody.pkl";
    "tshufflenetv2k30" => TORCHHUB, "v0.12.10/tshufflenetv2k30-210628-075118-posetrack2018-cocokpst-slurm668247-o25-3d734bb8.pkl";
}

impl Published {
    /// The checkpoint named `name`.
    pub fn find(name: &str) -> Option<Self> {
        PUBLISHED.iter().copied().find(|p| p.name == name)
    }

    /// Its download URL.
    pub fn url(&self) -> String {
        self.url.replace("{TORCHHUB}", TORCHHUB).replace("{VITA}", VITA).replace("{ASSETS}", ASSETS)
    }
}

/// torch hub's checkpoint cache: `$TORCH_HOME/hub/checkpoints`, else
/// `$XDG_CACHE_HOME/torch/hub/checkpoints`, else `~/.cache/torch/hub/checkpoints`.
pub fn cache_dir() -> Option<PathBuf> {
    let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from);
    let torch = var("TORCH_HOME")
        .or_else(|| var("XDG_CACHE_HOME").map(|c| c.join("torch")))
        .or_else(|| var("HOME").map(|h| h.join(".cache/torch")))?;
    Some(torch.join("hub/checkpoints"))
}

/// The SHA-256 prefix torch hub expects of a file: what follows the first `-` that starts a
/// run of lowercase hex digits ending at a `.` (`HASH_REGEX = r'-([a-f0-9]*)\.'`).
pub fn hash_prefix(file_name: &str) -> Option<&str> {
    file_name.match_indices('-').find_map(|(i, _)| {
        let rest = &file_name[i + 1..];
        let end = rest.find(|c: char| !matches!(c, '0'..='9' | 'a'..='f')).unwrap_or(rest.len());
        rest[end..].starts_with('.').then(|| &rest[..end])
    })
}

/// A checkpoint as its user names it (openpifpaf's `--checkpoint`), as a local file.
///
/// An existing path is used as is; a URL (`http://`, `https://`) or a published name is fetched
/// into the cache unless already there, calling `progress(bytes_done, bytes_total)`. Anything
/// else, or a failed download, is an error that says how to pass a local file.
pub fn resolve(checkpoint: &str, progress: &mut dyn FnMut(u64, Option<u64>)) -> Result<PathBuf> {
    let path = Path::new(checkpoint);
    if path.is_file() {
        return Ok(path.to_owned());
    }
    let fail = |reason: String| Error::Checkpoint { checkpoint: checkpoint.to_owned(), reason };
    let url =
        match (checkpoint.starts_with("http://") || checkpoint.starts_with("https://"), Published::find(checkpoint)) {
            (true, _) => checkpoint.to_owned(),
            (false, Some(published)) => match std::env::var("PIFPAF_CHECKPOINT_MIRROR") {
                // For offline use and tests: the published file name under another base URL.
                Ok(mirror) if !mirror.is_empty() => {
                    let url = published.url();
                    format!("{}/{}", mirror.trim_end_matches('/'), url.rsplit('/').next().unwrap_or_default())
                }
                _ => published.url(),
            },
            (false, None) => {
                let names: Vec<&str> = PUBLISHED.iter().map(|p| p.name).collect();
                return Err(fail(format!(
                    "no such file, and not a published checkpoint (those are: {})",
                    names.join(", ")
                )));
            }
        };
    let file_name = url.rsplit('/').next().filter(|n| !n.is_empty() && *n != "..").unwrap_or("checkpoint.pkl");
    let dir = cache_dir().ok_or_else(|| fail("no cache directory: set TORCH_HOME".into()))?;
    let cached = dir.join(file_name);
    if cached.is_file() {
        return Ok(cached);
    }
    std::fs::create_dir_all(&dir).map_err(|e| fail(format!("cannot create {}: {e}", dir.display())))?;
    download(&url, &cached, hash_prefix(file_name), progress).map_err(|reason| {
        fail(format!(
            "{reason}. Without a network, download {url} elsewhere and give its local path as the \
             checkpoint (or place it at {})",
            cached.display()
        ))
    })?;
    Ok(cached)
}

/// Downloads `url` to `dest` through a `.partial` file that becomes `dest` only complete and
/// with the expected hash prefix.
#[cfg(feature = "download")]
fn download(
    url: &str,
    dest: &Path,
    hash_prefix: Option<&str>,
    progress: &mut dyn FnMut(u64, Option<u64>),
) -> std::result::Result<(), String> {
    use sha2::{Digest, Sha256};
    use std::io::{Read, Write};

    let partial = dest.with_extension("partial");
    let result = (|| {
        let config = ureq::Agent::config_builder()
            .timeout_connect(Some(std::time::Duration::from_secs(30)))
            .timeout_recv_body(Some(std::time::Duration::from_secs(600)))
            .build();
        let agent: ureq::Agent = config.into();
        let response = agent.get(url).call().map_err(|e| format!("cannot download {url}: {e}"))?;
        let total = response.headers().get("content-length").and_then(|v| v.to_str().ok()?.parse().ok());
        let mut body = response.into_body().into_with_config().limit(u64::MAX).reader();
        let mut file =
            std::fs::File::create(&partial).map_err(|e| format!("cannot write {}: {e}", partial.display()))?;
        let mut hasher = Sha256::new();
        let mut buffer = vec![0u8; 1 << 16];
        let mut done = 0u64;
        loop {
            let n = body.read(&mut buffer).map_err(|e| format!("download of {url} broke off: {e}"))?;
            if n == 0 {
                break;
            }
            hasher.update(&buffer[..n]);
            file.write_all(&buffer[..n]).map_err(|e| format!("cannot write {}: {e}", partial.display()))?;
            done += n as u64;
            progress(done, total);
        }
        if total.is_some_and(|t| t != done) {
            return Err(format!("download of {url} broke off after {done} bytes"));
        }
        file.sync_all().map_err(|e| format!("cannot write {}: {e}", partial.display()))?;
        let digest: String = hasher.finalize().iter().map(|b| format!("{b:02x}")).collect();
        if let Some(prefix) = hash_prefix
            && !digest.starts_with(prefix)
        {
            return Err(format!("{url} has SHA-256 {digest}, the file name expects {prefix}..."));
        }
        std::fs::rename(&partial, dest).map_err(|e| format!("cannot write {}: {e}", dest.display()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    result
}

/// Without the `download` feature nothing is fetched.
#[cfg(not(feature = "download"))]
fn download(
    url: &str,
    _: &Path,
    _: Option<&str>,
    _: &mut dyn FnMut(u64, Option<u64>),
) -> std::result::Result<(), String> {
    Err(format!("cannot download {url}: downloads are not built in (pifpaf-nn's `download` feature)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every published checkpoint pifpaf knows has openpifpaf's URL
    /// (`reference/checkpoint_urls_fixture.py`); those it leaves out are of architectures
    /// (MobileNet) or datasets (COCO detection, nuScenes) it does not build.
    #[test]
    fn published_urls_are_openpifpafs() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../reference/fixtures/checkpoint_urls.json");
        let urls: std::collections::BTreeMap<String, String> =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        for published in PUBLISHED {
            assert_eq!(Some(&published.url()), urls.get(published.name), "{}", published.name);
        }
        let left_out: Vec<&str> =
            urls.keys().map(String::as_str).filter(|name| Published::find(name).is_none()).collect();
        assert!(
            left_out
                .iter()
                .all(|name| name.starts_with("mobilenet") || name.ends_with("-cocodet") || name.ends_with("-nuscenes")),
            "{left_out:?}"
        );
    }

    #[test]
    fn hash_prefixes_follow_torch_hub() {
        assert_eq!(
            hash_prefix("shufflenetv2k16-210820-232500-cocokp-slurm726069-edge513-o10s-7189450a.pkl"),
            Some("7189450a")
        );
        assert_eq!(hash_prefix("shufflenetv2k16-201113-135121-apollo.pkl.epoch290"), None);
        assert_eq!(hash_prefix("sk16_apollo_66kp.pkl"), None);
    }

    #[test]
    fn every_published_name_has_a_url() {
        for published in PUBLISHED {
            let url = published.url();
            assert!(url.starts_with("http://github.com/") && !url.contains('{'), "{url}");
        }
        assert!(Published::find("shufflenetv2k16").is_some());
    }
}
