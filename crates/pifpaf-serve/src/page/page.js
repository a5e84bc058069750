// pifpaf's page: an image posted to /v1/predict, or webcam frames through the WebSocket
// /v1/stream, and their poses drawn as openpifpaf draws them (connection i in tab20[i % 20],
// dashed below a confidence of 0.5, white joints; tracks in the colour of their id).
'use strict';

const canvas = document.getElementById('canvas');
const context = canvas.getContext('2d');
const status = document.getElementById('status');
const fps = document.getElementById('fps');
const video = document.getElementById('video');
const cameraButton = document.getElementById('camera');
let meta = null;

async function networkMeta() {
  if (meta === null) {
    const response = await fetch('/v1/meta');
    meta = await response.json();
  }
  return meta;
}

function say(text, error = false) {
  status.textContent = text;
  status.className = error ? 'error' : '';
}

// poses: openpifpaf's JSON (keypoints flat [x, y, c, ...]), with track_id for streams
function draw(image, poses) {
  canvas.width = image.width;
  canvas.height = image.height;
  context.drawImage(image, 0, 0);
  const width = Math.max(2, Math.round(Math.max(canvas.width, canvas.height) / 160));
  for (const pose of poses) {
    const k = pose.keypoints;
    const tracked = pose.track_id !== undefined;
    meta.skeleton.forEach(([a, b], i) => {
      const ca = k[3 * a + 2];
      const cb = k[3 * b + 2];
      if (!(ca > 0 && cb > 0)) return;
      context.strokeStyle = meta.colors[(tracked ? pose.track_id : i) % meta.colors.length];
      context.lineWidth = width;
      context.lineCap = 'round';
      context.setLineDash(ca > 0.5 && cb > 0.5 ? [] : [3.7 * width, 1.6 * width]);
      context.beginPath();
      context.moveTo(k[3 * a], k[3 * a + 1]);
      context.lineTo(k[3 * b], k[3 * b + 1]);
      context.stroke();
    });
    context.setLineDash([]);
    context.fillStyle = '#ffffff';
    for (let j = 0; 3 * j < k.length; j += 1) {
      if (!(k[3 * j + 2] > 0)) continue;
      context.beginPath();
      context.arc(k[3 * j], k[3 * j + 1], width / 2 + 1, 0, 2 * Math.PI);
      context.fill();
    }
    if (tracked) {
      context.fillStyle = meta.colors[pose.track_id % meta.colors.length];
      context.font = `${6 * width}px sans-serif`;
      context.fillText(String(pose.track_id), pose.bbox[0], Math.max(pose.bbox[1], 6 * width));
    }
  }
  canvas.dataset.poses = String(poses.length);
}

document.getElementById('file').addEventListener('change', async (event) => {
  const file = event.target.files[0];
  if (!file) return;
  say('predicting ...');
  try {
    await networkMeta();
    const image = await createImageBitmap(file);
    const started = performance.now();
    const response = await fetch('/v1/predict', { method: 'POST', body: file, headers: { 'Content-Type': file.type || 'application/octet-stream' } });
    const body = await response.json();
    if (!response.ok) throw new Error(body.error || response.statusText);
    draw(image, body);
    say(`${body.length} poses in ${Math.round(performance.now() - started)} ms`);
  } catch (error) {
    canvas.dataset.poses = '';
    say(String(error.message || error), true);
  }
});

let camera = null;

async function startCamera() {
  await networkMeta();
  const stream = await navigator.mediaDevices.getUserMedia({ video: { width: 640, height: 480 } });
  video.srcObject = stream;
  await video.play();
  const scheme = location.protocol === 'https:' ? 'wss:' : 'ws:';
  const socket = new WebSocket(`${scheme}//${location.host}/v1/stream`);
  const grab = document.createElement('canvas');
  const state = { stream, socket, sent: null, last: performance.now(), rate: 0 };
  const send = () => {
    if (socket.readyState !== WebSocket.OPEN) return;
    grab.width = video.videoWidth;
    grab.height = video.videoHeight;
    grab.getContext('2d').drawImage(video, 0, 0);
    state.sent = grab.getContext('2d').getImageData(0, 0, grab.width, grab.height);
    grab.toBlob((blob) => { if (blob) socket.send(blob); }, 'image/jpeg', 0.85);
  };
  socket.onopen = send;
  socket.onmessage = async (event) => {
    const line = JSON.parse(event.data);
    const now = performance.now();
    state.rate = 0.8 * state.rate + 0.2 * (1000 / Math.max(1, now - state.last));
    state.last = now;
    fps.textContent = `${state.rate.toFixed(1)} frames/s`;
    if (line.error) say(line.error, true);
    else {
      draw(await createImageBitmap(state.sent), line.predictions);
      say(`frame ${line.frame}: ${line.predictions.length} poses`);
    }
    send();
  };
  socket.onclose = (event) => { if (camera === state) say(`stream closed ${event.reason || ''}`, event.code !== 1000); };
  return state;
}

function stopCamera() {
  camera.socket.close(1000);
  camera.stream.getTracks().forEach((track) => track.stop());
  camera = null;
  cameraButton.textContent = 'Start the webcam';
}

cameraButton.addEventListener('click', async () => {
  if (camera) {
    stopCamera();
    return;
  }
  try {
    camera = await startCamera();
    cameraButton.textContent = 'Stop the webcam';
  } catch (error) {
    say(`webcam: ${error.message || error}`, true);
  }
});
