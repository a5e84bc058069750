//! `pifpaf serve` end to end, the binary on a loopback port with the detector fixture: the
//! poses of `pifpaf predict` over `POST /v1/predict` (concurrent requests batched), the tracks
//! of `pifpaf video` over `GET /v1/stream`, openpifpafwebdemo's endpoints, and every kind of
//! bad request answered with its status while the server goes on; graceful shutdown on SIGTERM.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use crate::common::{pifpaf, shared, temp_dir};

fn detector() -> PathBuf {
    shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl")
}

/// The detector fixture's images (it finds people on these, at long edge 321).
fn images() -> Vec<PathBuf> {
    ["000000000790", "000000030752", "000000037666", "000000084533", "000000463557", "000000535506"]
        .iter()
        .map(|id| shared().join(format!("data/coco-mini/train2017/{id}.jpg")))
        .collect()
}

/// A running `pifpaf serve`, killed when dropped.
struct Server {
    child: Child,
    address: String,
    log: std::sync::Mutex<std::sync::mpsc::Receiver<String>>,
}

impl Server {
    fn start(extra: &[&str]) -> Self {
        Self::start_with(&detector(), extra)
    }

    fn start_with(checkpoint: &std::path::Path, extra: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pifpaf"))
            .args(["serve", "--checkpoint", checkpoint.to_str().unwrap(), "--device", "cpu", "--port", "0"])
            .args(extra)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stderr = BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        let address = loop {
            line.clear();
            assert!(stderr.read_line(&mut line).unwrap() > 0, "pifpaf serve ended before it listened");
            if let Some(address) = line.trim().strip_prefix("pifpaf serve: listening on http://") {
                break address.to_owned();
            }
        };
        let (sender, log) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in stderr.lines().map_while(Result::ok) {
                let _ = sender.send(line);
            }
        });
        Self { child, address, log: std::sync::Mutex::new(log) }
    }

    /// One HTTP/1.1 request on a connection of its own: (status, head, body).
    fn request(&self, method: &str, path: &str, content_type: Option<&str>, body: &[u8]) -> Response {
        let mut stream = TcpStream::connect(&self.address).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
        let mut head = format!("{method} {path} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n", self.address);
        if let Some(content_type) = content_type {
            head += &format!("Content-Type: {content_type}\r\n");
        }
        head += &format!("Content-Length: {}\r\n\r\n", body.len());
        // a server refusing a large body may close before reading it all
        let _ = stream.write_all(head.as_bytes()).and_then(|()| stream.write_all(body));
        let mut answer = Vec::new();
        let _ = stream.read_to_end(&mut answer);
        Response::parse(&answer)
    }

    fn post(&self, path: &str, body: &[u8]) -> Response {
        self.request("POST", path, Some("image/jpeg"), body)
    }

    fn get(&self, path: &str) -> Response {
        self.request("GET", path, None, b"")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Response {
    status: u16,
    head: String,
    body: Vec<u8>,
}

impl Response {
    fn parse(bytes: &[u8]) -> Self {
        let split = bytes.windows(4).position(|w| w == b"\r\n\r\n").expect("an HTTP answer");
        let head = String::from_utf8_lossy(&bytes[..split]).to_lowercase();
        let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
        Self { status, head, body: bytes[split + 4..].to_vec() }
    }

    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }

    /// The error message of a JSON error answer.
    fn error(&self) -> String {
        self.json()["error"].as_str().unwrap().to_owned()
    }
}

/// `pifpaf predict`'s `.predictions.json` of each image.
fn predicted() -> Vec<Vec<u8>> {
    let tmp = temp_dir("serve-predict");
    let dir = tmp.path();
    let images = images();
    let checkpoint = detector();
    let mut args =
        vec!["predict", "--checkpoint", checkpoint.to_str().unwrap(), "--device", "cpu", "--long-edge", "321"];
    args.extend(images.iter().map(|p| p.to_str().unwrap()));
    args.extend(["--json-output", dir.to_str().unwrap(), "-q"]);
    let output = pifpaf(&args);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let file = |p: &PathBuf| dir.join(format!("{}.predictions.json", p.file_name().unwrap().to_str().unwrap()));
    images.iter().map(|p| std::fs::read(file(p)).unwrap()).collect()
}

fn metric(metrics: &str, name: &str) -> f64 {
    let line = metrics.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("{name} not in\n{metrics}"));
    line.rsplit(' ').next().unwrap().parse().unwrap()
}

#[test]
fn predict_over_http_gives_the_poses_of_pifpaf_predict_in_batches() {
    let expected = predicted();
    let server = Server::start(&["--long-edge", "321", "--max-batch", "4", "--max-wait-ms", "300"]);
    let bodies: Vec<Vec<u8>> = images().iter().map(|p| std::fs::read(p).unwrap()).collect();
    // all at once: the images of one size share network batches
    let answers: Vec<Response> = std::thread::scope(|scope| {
        let server = &server;
        let requests: Vec<_> =
            bodies.iter().map(|body| scope.spawn(move || server.post("/v1/predict", body))).collect();
        requests.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let mut poses = 0;
    for ((answer, expected), image) in answers.iter().zip(&expected).zip(images()) {
        assert_eq!(answer.status, 200, "{}", String::from_utf8_lossy(&answer.body));
        assert!(answer.head.contains("content-type: application/json"), "{}", answer.head);
        assert_eq!(answer.body, *expected, "{}: the bytes of pifpaf predict's .predictions.json", image.display());
        poses += answer.json().as_array().unwrap().len();
    }
    assert_eq!(poses, 9, "the detector fixture's poses (meta.json n_predictions)");
    // a multipart form, a per-request long edge and decoder option
    let boundary = "pifpafboundary";
    let mut form = format!(
        "--{boundary}\r\nContent-Disposition: form-data; name=\"image\"; filename=\"a.jpg\"\r\nContent-Type: image/jpeg\r\n\r\n"
    )
    .into_bytes();
    form.extend(&bodies[0]);
    form.extend(format!("\r\n--{boundary}--\r\n").as_bytes());
    let multipart =
        server.request("POST", "/v1/predict", Some(&format!("multipart/form-data; boundary={boundary}")), &form);
    assert_eq!((multipart.status, &multipart.body), (200, &expected[0]));
    let options = server.post("/v1/predict?seed_threshold=0.99&long-edge=321", &bodies[0]);
    assert_eq!(options.status, 200);
    assert!(options.json().as_array().unwrap().is_empty(), "no seed reaches 0.99");
    let metrics = String::from_utf8(server.get("/metrics").body).unwrap();
    assert_eq!(metric(&metrics, "pifpaf_images_total"), 8.0);
    assert_eq!(metric(&metrics, "pifpaf_http_requests_total{path=\"/v1/predict\",status=\"200\"}"), 8.0);
    let batches = metric(&metrics, "pifpaf_batch_size_count");
    let images = metric(&metrics, "pifpaf_batch_size_sum");
    assert!(batches < images, "{batches} batches for {images} images: concurrent requests share batches\n{metrics}");
    for name in [
        "pifpaf_queue_depth",
        "pifpaf_frames_per_second",
        "pifpaf_http_request_duration_seconds_bucket",
        "pifpaf_streams",
    ] {
        metric(&metrics, name);
    }
    let health = server.get("/healthz");
    assert_eq!((health.status, health.json()["status"].as_str()), (200, Some("ok")));
}

#[test]
fn bad_requests_get_their_status_and_the_server_goes_on() {
    let server = Server::start(&["--long-edge", "321", "--max-body-bytes", "250000", "--max-image-pixels", "300000"]);
    let image = std::fs::read(&images()[0]).unwrap();
    let mut big = Vec::new();
    let large = pifpaf::image::RgbImage::from_pixel(800, 500, pifpaf::image::Rgb([90, 90, 90]));
    large.write_to(&mut std::io::Cursor::new(&mut big), pifpaf::image::ImageFormat::Png).unwrap();
    let mut absurd = big.clone();
    // a PNG header claiming 100000 x 100000 pixels
    absurd[16..24].copy_from_slice(&[0, 1, 0x86, 0xA0, 0, 1, 0x86, 0xA0]);
    let crc = crc32(&absurd[12..29]);
    absurd[29..33].copy_from_slice(&crc.to_be_bytes());
    let cases: Vec<(&str, Vec<u8>, u16, &str)> = vec![
        ("/v1/predict", b"not an image".to_vec(), 400, "cannot decode"),
        ("/v1/predict", image[..image.len() / 2].to_vec(), 400, "request body"),
        ("/v1/predict", Vec::new(), 400, "empty"),
        ("/v1/predict", vec![0; 300_000], 413, "request body"),
        ("/v1/predict", big, 413, "800x500"),
        ("/v1/predict", absurd, 413, "100000x100000"),
        ("/v1/predict?seed_treshold=0.3", image.clone(), 400, "seed_treshold"),
        ("/v1/predict?caf_th=NaN", image.clone(), 400, "caf_th"),
        ("/v1/predict?long_edge=100000", image.clone(), 413, "long edge"),
        ("/v1/predict?long_edge=%ZZ", image.clone(), 400, "query"),
        ("/process", b"{\"image\": 3}".to_vec(), 400, "no image"),
        ("/process", b"{\"image\": \"data:image/png;base64,!!!\"}".to_vec(), 400, "base64"),
    ];
    for (path, body, status, named) in cases {
        let answer = server.post(path, &body);
        assert_eq!(answer.status, status, "{path}: {}", String::from_utf8_lossy(&answer.body));
        let error = answer.error();
        assert!(error.contains(named), "{path}: {error:?} does not name {named:?}");
    }
    assert_eq!(server.get("/v1/nothing").status, 404);
    assert_eq!(server.request("GET", "/v1/predict", None, b"").status, 405);
    // and the server still answers
    let answer = server.post("/v1/predict", &image);
    assert_eq!(answer.status, 200);
    assert!(!answer.json().as_array().unwrap().is_empty());
    let metrics = String::from_utf8(server.get("/metrics").body).unwrap();
    assert_eq!(metric(&metrics, "pifpaf_http_requests_total{path=\"/v1/predict\",status=\"413\"}"), 4.0);
}

/// A PNG of `width` x `height` pixels, a colour gradient (small to send, slow to decode).
fn large_png(width: u32, height: u32) -> Vec<u8> {
    use pifpaf::image::{ImageFormat, Rgb, RgbImage};
    let gradient =
        RgbImage::from_fn(width, height, |x, y| Rgb([(x % 251) as u8, (y % 241) as u8, ((x + y) % 239) as u8]));
    let mut png = std::io::Cursor::new(Vec::new());
    gradient.write_to(&mut png, ImageFormat::Png).unwrap();
    png.into_inner()
}

/// PNG's chunk checksum (CRC-32, ISO 3309).
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &byte in bytes {
        crc ^= u32::from(byte);
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

#[test]
fn a_full_queue_and_a_timeout_are_503_with_retry_after() {
    // the first image holds the queue while its batch waits 3 s for more
    let server =
        Server::start(&["--long-edge", "321", "--max-batch", "8", "--max-wait-ms", "3000", "--queue-size", "2"]);
    let image = std::fs::read(&images()[0]).unwrap();
    let answers: Vec<Response> = std::thread::scope(|scope| {
        let requests: Vec<_> = (0..5).map(|_| scope.spawn(|| server.post("/v1/predict", &image))).collect();
        requests.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let mut statuses: Vec<u16> = answers.iter().map(|a| a.status).collect();
    statuses.sort();
    assert_eq!(statuses, [200, 200, 503, 503, 503]);
    for answer in answers.iter().filter(|a| a.status == 503) {
        assert!(answer.head.contains("retry-after: 1"), "{}", answer.head);
        assert!(answer.error().contains("retry later"));
    }
    drop(server);
    // a 16-megapixel image: its request times out in its decoding, which goes on for long after
    let server = Server::start(&["--long-edge", "321", "--request-timeout-ms", "1", "--queue-size", "1"]);
    let image = large_png(4000, 4000);
    let answer = server.post("/v1/predict", &image);
    assert_eq!(answer.status, 503);
    assert!(answer.error().contains("no result within"), "{}", answer.error());
    // the timed-out request's work goes on, and keeps its place in the queue meanwhile
    let next = server.post("/v1/predict", &image);
    assert_eq!(next.status, 503);
    assert!(next.error().contains("in progress"), "{}", next.error());
}

#[test]
fn openpifpafwebdemo_endpoints_give_its_formats() {
    let server = Server::start(&["--long-edge", "321"]);
    let image = std::fs::read(&images()[0]).unwrap();
    let poses = server.post("/v1/predict", &image).json();
    let pose = &poses[0];
    let (w, h) = (640.0, 422.0);
    let human = server.post("/v1/human-poses?channel=abc123&pw=x", &image);
    assert_eq!(human.status, 200);
    assert!(human.head.contains("access-control-allow-origin: *"), "{}", human.head);
    let human = human.json();
    assert_eq!(human["width_height"], serde_json::json!([640, 422]));
    assert_eq!(human["channel"], "abc123");
    let annotation = &human["annotations"][0];
    assert_eq!(annotation["score"], pose["score"]);
    for (j, keypoint) in annotation["keypoints"].as_array().unwrap().iter().enumerate() {
        let [x, y, c] = [0, 1, 2].map(|i| keypoint[i].as_f64().unwrap());
        let expected = |i: usize| pose["keypoints"][3 * j + i].as_f64().unwrap();
        assert!((x * w - expected(0)).abs() < 0.01 && (y * h - expected(1)).abs() < 0.01, "keypoint {j}");
        assert!((c - expected(2)).abs() < 0.006, "keypoint {j}");
    }
    use base64::Engine;
    let url = format!("data:image/jpeg;base64,{}", base64::engine::general_purpose::STANDARD.encode(&image));
    let body = serde_json::json!({"image": url, "image_id": 7}).to_string();
    let process = server.request("POST", "/process", Some("application/json"), body.as_bytes());
    assert_eq!(process.status, 200);
    let sets = process.json();
    assert_eq!(sets.as_array().unwrap().len(), poses.as_array().unwrap().len());
    assert_eq!((sets[0]["detection_id"].as_u64(), &sets[0]["width_height"]), (Some(0), &serde_json::json!([640, 422])));
    let x = sets[0]["coordinates"][5][0].as_f64().unwrap() * (w - 1.0);
    assert!((x - pose["keypoints"][15].as_f64().unwrap()).abs() < 0.01);
    let preflight = server.request("OPTIONS", "/v1/human-poses", None, b"");
    assert!(preflight.status < 300 && preflight.head.contains("access-control-allow-origin: *"), "{}", preflight.head);
    // the page and what it draws with
    let page = server.get("/");
    assert!(page.status == 200 && String::from_utf8_lossy(&page.body).contains("/page.js"));
    assert_eq!(server.get("/page.js").status, 200);
    let meta = server.get("/v1/meta").json();
    assert_eq!(meta["skeleton"].as_array().unwrap().len(), 19);
    assert_eq!(meta["colors"][0], "#1f77b4");
}

/// `pifpaf video`'s lines for FRAMES copies of the first image.
fn video_lines(checkpoint: &std::path::Path, frames: &std::path::Path, long_edge: &str) -> Vec<Value> {
    let output = pifpaf(&[
        "video",
        "--source",
        frames.to_str().unwrap(),
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--device",
        "cpu",
        "--long-edge",
        long_edge,
        "-q",
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// The stream's lines for the frames in `frames`, in order.
fn stream_lines(server: &Server, frames: &[Vec<u8>], query: &str) -> Vec<Value> {
    let url = format!("ws://{}/v1/stream{query}", server.address);
    let (mut socket, _) = tungstenite::connect(url).unwrap();
    let mut lines = Vec::new();
    for frame in frames {
        socket.send(tungstenite::Message::Binary(frame.clone().into())).unwrap();
        match socket.read().unwrap() {
            tungstenite::Message::Text(text) => lines.push(serde_json::from_str(&text).unwrap()),
            other => panic!("{other:?}"),
        }
    }
    let _ = socket.close(None);
    lines
}

#[test]
fn the_stream_tracks_as_pifpaf_video() {
    const FRAMES: usize = 4;
    let tmp = temp_dir("serve-stream");
    let dir = tmp.path();
    let image = std::fs::read(&images()[0]).unwrap();
    for k in 0..FRAMES {
        std::fs::write(dir.join(format!("{k:03}.jpg")), &image).unwrap();
    }
    let frames = vec![image.clone(); FRAMES];
    // the detector through the pose-similarity tracker
    let server = Server::start(&["--long-edge", "321"]);
    let expected = video_lines(&detector(), dir, "321");
    assert!(expected.iter().all(|l| !l["predictions"].as_array().unwrap().is_empty()));
    assert_eq!(stream_lines(&server, &frames, ""), expected);
    // each connection a tracker of its own: a second one starts at frame 1, track 1
    assert_eq!(stream_lines(&server, &frames[..1], ""), expected[..1]);
    // a bad frame is answered and the stream goes on
    let mixed = stream_lines(&server, &[b"junk".to_vec(), image.clone()], "");
    assert!(mixed[0]["error"].as_str().unwrap().contains("cannot decode"), "{}", mixed[0]);
    assert_eq!(mixed[1]["predictions"], expected[0]["predictions"]);
    drop(server);
    // the tracking network fixture through the TCAF tracker
    let tracking = shared().join("reference/fixtures/network/tshufflenetv2k16/tshufflenetv2k16.pkl");
    let server = Server::start_with(&tracking, &["--long-edge", "161"]);
    assert_eq!(stream_lines(&server, &frames, ""), video_lines(&tracking, dir, "161"));
    let metrics = String::from_utf8(server.get("/metrics").body).unwrap();
    assert_eq!(metric(&metrics, "pifpaf_frames_total"), FRAMES as f64);
}

#[test]
fn a_short_load_test_loses_nothing() {
    let server = Server::start(&["--long-edge", "321", "--max-batch", "4"]);
    let url = format!("http://{}/v1/predict", server.address);
    let images = images();
    let mut args = vec!["bench", "serve", "--url", &url, "--clients", "4", "--requests", "12"];
    args.extend(images.iter().map(|p| p.to_str().unwrap()));
    let output = pifpaf(&args);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    let summary: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(
        (summary["ok"].as_u64(), summary["errors"].as_u64(), summary["lost"].as_u64()),
        (Some(12), Some(0), Some(0)),
        "{stdout}"
    );
    assert!(summary["p99_ms"].as_f64().unwrap() >= summary["p50_ms"].as_f64().unwrap());
    let metrics = String::from_utf8(server.get("/metrics").body).unwrap();
    assert_eq!(metric(&metrics, "pifpaf_images_total"), 12.0);
}

#[cfg(unix)]
#[test]
fn sigterm_finishes_the_requests_in_flight_and_refuses_new_ones() {
    let mut server = Server::start(&["--long-edge", "321", "--max-wait-ms", "1500", "--max-batch", "8"]);
    let image = std::fs::read(&images()[0]).unwrap();
    std::thread::scope(|scope| {
        let server = &server;
        let in_flight = scope.spawn(|| server.post("/v1/predict", &image));
        std::thread::sleep(Duration::from_millis(500));
        // SAFETY: signalling a child process of this test.
        assert_eq!(unsafe { libc::kill(server.child.id() as i32, libc::SIGTERM) }, 0);
        std::thread::sleep(Duration::from_millis(200));
        assert!(TcpStream::connect(&server.address).is_err(), "new connections are refused");
        let answer = in_flight.join().unwrap();
        assert_eq!(answer.status, 200, "{}", String::from_utf8_lossy(&answer.body));
    });
    let status = server.child.wait().unwrap();
    assert!(status.success(), "{status}");
    let log: Vec<String> = server.log.lock().unwrap().try_iter().collect();
    assert!(log.iter().any(|l| l.contains("pifpaf serve: stopped")), "{log:?}");
}

/// The page in headless Chromium (Debian's `chromium` and `chromium-driver`; `.ci/run` installs
/// them), driven through WebDriver: an uploaded fixture image shows its poses, the webcam (the
/// browser's fake camera) streams frames through the tracker; screenshots are saved.
#[test]
fn the_page_shows_the_poses_of_an_uploaded_image_in_chromium() {
    let driver = which("chromedriver").expect("chromedriver, from Debian's chromium-driver (as .ci/run installs it)");
    let server = Server::start(&["--long-edge", "321"]);
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut chromedriver = Command::new(driver).arg(format!("--port={port}")).stdout(Stdio::null()).spawn().unwrap();
    let tmp = temp_dir("serve-page");
    let dir = tmp.path();
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let result = runtime.block_on(drive_page(port, &server.address, dir));
    let _ = chromedriver.kill();
    let _ = chromedriver.wait();
    let (image_poses, frames) = result.unwrap();
    let predicted = server.post("/v1/predict", &std::fs::read(&images()[0]).unwrap()).json();
    assert_eq!(image_poses, predicted.as_array().unwrap().len());
    assert!(image_poses > 0);
    assert!(frames >= 2, "{frames} webcam frames tracked");
    for shot in ["upload.png", "webcam.png"] {
        let png = pifpaf::image::open(dir.join(shot)).unwrap();
        assert!(png.width() > 100 && png.height() > 100, "{shot}");
    }
    eprintln!("screenshots in {}", dir.display());
}

fn which(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?.to_str()?.split(':').map(|d| PathBuf::from(d).join(program)).find(|p| p.is_file())
}

/// Uploads the image, then runs the webcam: (poses shown for the image, frames tracked).
async fn drive_page(
    port: u16,
    address: &str,
    dir: &std::path::Path,
) -> Result<(usize, u64), fantoccini::error::CmdError> {
    use fantoccini::{ClientBuilder, Locator};
    let capabilities = serde_json::json!({
        "goog:chromeOptions": {
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--use-fake-ui-for-media-stream", "--use-fake-device-for-media-stream",
                     "--window-size=1000,900"]
        }
    });
    let capabilities = capabilities.as_object().unwrap().clone();
    let mut connected = None;
    for _ in 0..100 {
        match ClientBuilder::rustls()
            .unwrap()
            .capabilities(capabilities.clone())
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
        {
            Ok(client) => {
                connected = Some(client);
                break;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
    let client = connected.expect("chromedriver answers");
    let outcome = async {
        client.goto(&format!("http://{address}/")).await?;
        let image = images()[0].canonicalize().unwrap();
        client.find(Locator::Id("file")).await?.send_keys(image.to_str().unwrap()).await?;
        let shown = wait_for(&client, "return document.getElementById('canvas').dataset.poses").await?;
        std::fs::write(dir.join("upload.png"), client.screenshot().await?).unwrap();
        client.find(Locator::Id("camera")).await?.click().await?;
        let status = "const s = document.getElementById('status').textContent; \
                      const m = s.match(/^frame (\\d+):/); return m && Number(m[1]) >= 2 ? m[1] : ''";
        let frames = wait_for(&client, status).await?;
        std::fs::write(dir.join("webcam.png"), client.screenshot().await?).unwrap();
        Ok::<_, fantoccini::error::CmdError>((shown.parse().unwrap_or(usize::MAX), frames.parse().unwrap_or(0)))
    }
    .await;
    let _ = client.close().await;
    outcome
}

/// Polls `script` until it returns a non-empty string (30 s at most).
async fn wait_for(client: &fantoccini::Client, script: &str) -> Result<String, fantoccini::error::CmdError> {
    for _ in 0..300 {
        if let Some(text) = client.execute(script, vec![]).await?.as_str().filter(|s| !s.is_empty()) {
            return Ok(text.to_owned());
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let status = client.execute("return document.getElementById('status').textContent", vec![]).await?;
    panic!("the page never got there: {script}; its status: {status}");
}
