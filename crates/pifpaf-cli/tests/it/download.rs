//! `--checkpoint` by URL and by published name, against an HTTP server on 127.0.0.1 serving the
//! tiny fixture checkpoint: download into torch hub's cache (`TORCH_HOME`), the hash check of
//! the file name's SHA-256 prefix, reuse of the cached file, and the message when offline.

use crate::common::{temp_dir, tiny};

use std::path::Path;
use std::process::{Command, Output};

use sha2::{Digest, Sha256};

/// Serves `body` for every request until dropped; returns the base URL.
fn serve(body: Vec<u8>) -> (String, std::thread::JoinHandle<()>, std::sync::Arc<tiny_http::Server>) {
    let server = std::sync::Arc::new(tiny_http::Server::http("127.0.0.1:0").unwrap());
    let url = format!("http://{}", server.server_addr().to_ip().unwrap());
    let serving = server.clone();
    let thread = std::thread::spawn(move || {
        for request in serving.incoming_requests() {
            let _ = request.respond(tiny_http::Response::from_data(body.clone()));
        }
    });
    (url, thread, server)
}

fn fields(checkpoint: &str, torch_home: &Path, env: &[(&str, &str)]) -> Output {
    let out = torch_home.join("out.npz");
    let input = tiny().join("input.npy");
    let mut command = Command::new(env!("CARGO_BIN_EXE_pifpaf"));
    command.args([
        "fields",
        "--checkpoint",
        checkpoint,
        "--input",
        input.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    command.env("TORCH_HOME", torch_home).envs(env.iter().copied());
    command.output().unwrap()
}

#[test]
fn a_url_is_downloaded_once_into_the_cache() {
    let body = std::fs::read(tiny().join("tiny.pkl")).unwrap();
    let hash: String = Sha256::digest(&body).iter().take(4).map(|b| format!("{b:02x}")).collect();
    let (url, thread, server) = serve(body.clone());
    let home_dir = temp_dir("url");
    let home = home_dir.path();
    let checkpoint = format!("{url}/v0/tiny-{hash}.pkl");
    let output = fields(&checkpoint, home, &[]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let cached = home.join(format!("hub/checkpoints/tiny-{hash}.pkl"));
    assert_eq!(std::fs::read(&cached).unwrap(), body);
    server.unblock();
    thread.join().unwrap();
    // The server is gone: the cached file serves.
    let output = fields(&checkpoint, home, &[]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
}

#[test]
fn a_published_name_with_the_wrong_content_fails_the_hash_check() {
    let (url, _thread, _server) = serve(std::fs::read(tiny().join("tiny.pkl")).unwrap());
    let home_dir = temp_dir("hash");
    let home = home_dir.path();
    let output = fields("shufflenetv2k16", home, &[("PIFPAF_CHECKPOINT_MIRROR", &url)]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("the file name expects 7189450a"), "{stderr}");
    let cache = home.join("hub/checkpoints");
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), 0, "nothing left in {}", cache.display());
}

#[test]
fn offline_names_say_how_to_pass_a_local_file() {
    let home_dir = temp_dir("offline");
    let home = home_dir.path();
    let output = fields("resnet50", home, &[("PIFPAF_CHECKPOINT_MIRROR", "http://127.0.0.1:1")]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("checkpoint resnet50: cannot download") && stderr.contains("--checkpoint PATH"),
        "{stderr}"
    );
    let output = fields("no-such-model", home, &[]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("not a published checkpoint") && stderr.contains("shufflenetv2k30"), "{stderr}");
}
