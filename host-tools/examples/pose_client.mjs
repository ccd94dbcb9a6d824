// Client of `patterntrack track`'s pose stream (ws://127.0.0.1:8765 by default).
//
// A browser page imports it as an ES module (pose_page.html, served by `track` itself
// at its own address); from the command line it runs on Node 20.10 or newer:
//   node host-tools/examples/pose_client.mjs [URL] [--poses N]
// URL: ws://127.0.0.1:8765 on this machine; from another machine
// wss://HOST:8765/?token=TOKEN (TOKEN from `patterntrack pair --show-token ID`; for a
// self-signed certificate run with NODE_EXTRA_CA_CERTS=cert.pem). Node 20 has
// WebSocket only behind --experimental-websocket: the script restarts itself with it.
// --poses N: exit 0 after N poses (exit 1 if the stream closes first).
//
// Each "pose" message gives a peer device's position (metres) and orientation (unit
// quaternion x, y, z, w) in the frame its "frame" field names ("module_ir": the
// module's IR camera; "phone_world": the AR session's world), in the SDK's axes:
// x right, y down, z forward. WebXR and Unity use other axes; toWebXR() and toUnity()
// below convert.

// SDK (x right, y down, z forward) -> WebXR (x right, y up, z backward): flip y and z.
// A rotation changes by the same flip on both sides: q' = (x, -y, -z, w).
export function toWebXR(pose) {
  const [x, y, z] = pose.position;
  const [qx, qy, qz, qw] = pose.quaternion;
  return { position: [x, -y, -z], orientation: [qx, -qy, -qz, qw] };
}

// SDK -> Unity (x right, y up, z forward, left-handed): flip y.
// Mirroring one axis turns q = (x, y, z, w) into (-x, y, -z, w).
export function toUnity(pose) {
  const [x, y, z] = pose.position;
  const [qx, qy, qz, qw] = pose.quaternion;
  return { position: [x, -y, z], rotation: [-qx, qy, -qz, qw] };
}

// Connect to `url` and call onPose(pose) for every pose (pose.frame says its frame),
// onLost(msg) when a peer is lost, onState(text) on connection changes. Reconnects
// after a second when the stream closes, unless `reconnect` is false. Returns
// { close() } to stop.
export function connect(url, { onPose, onLost = () => {}, onState = () => {}, reconnect = true }) {
  let ws = null;
  let stopped = false;
  const open = () => {
    ws = new WebSocket(url);
    ws.onopen = () => onState("connected");
    ws.onmessage = (event) => {
      const msg = JSON.parse(event.data);
      if (msg.type === "pose") onPose(msg);
      else if (msg.type === "lost") onLost(msg);
      else if (msg.type === "hello") onState(`hello: protocol ${msg.version}, axes ${msg.axes}`);
    };
    ws.onclose = (event) => {
      onState(`closed (${event.code})`);
      if (reconnect && !stopped) setTimeout(open, 1000); // track restarted
    };
    ws.onerror = () => onState("error");
  };
  open();
  return {
    close() {
      stopped = true;
      ws.close();
    },
  };
}

export function describe(pose) {
  const p = pose.position.map((v) => v.toFixed(3)).join(", ");
  const q = pose.quaternion.map((v) => v.toFixed(3)).join(", ");
  return `${pose.peer} [${pose.frame}] t=${pose.timestamp.toFixed(3)} p=(${p}) q=(${q}) quality=${pose.quality}`;
}

async function main(argv) {
  if (typeof WebSocket === "undefined") {
    // Node 20: WebSocket is there behind a flag; run again with it.
    const { spawnSync } = await import("node:child_process");
    const r = spawnSync(process.execPath, ["--experimental-websocket", ...process.argv.slice(1)], {
      stdio: "inherit",
    });
    if (r.error) console.error(`cannot restart node with --experimental-websocket: ${r.error.message}`);
    process.exit(r.status ?? 1);
  }
  const args = argv.slice(2);
  const at = args.indexOf("--poses");
  const want = at >= 0 ? Number(args.splice(at, 2)[1]) : 0;
  const url = args[0] || "ws://127.0.0.1:8765";
  let got = 0;
  const client = connect(url, {
    reconnect: want === 0,
    onPose: (pose) => {
      console.log(describe(pose));
      if (want && ++got >= want) {
        client.close();
        process.exit(0);
      }
    },
    onLost: (lost) => console.log(`${lost.peer} lost`),
    onState: (text) => {
      console.error(`${url}: ${text}`);
      if (want && text.startsWith("closed")) process.exit(1);
    },
  });
}

// Command-line use (not when a page or another module imports this file).
if (typeof process !== "undefined" && process.argv?.[1]?.endsWith("pose_client.mjs")) {
  await main(process.argv);
}
