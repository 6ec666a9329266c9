// Renders a run.mcap with docs/foxglove/layout.json in the open-source Foxglove Studio 1.48.0
// (npm @foxglove/studio-base) in headless Chromium, and saves a screenshot.
//
//   node docs/foxglove/screenshot.mjs --mcap runs/ellipse-asmc-seed1/run.mcap --out shot.png
//
// Run through docs/foxglove/screenshot.sh, which installs the packages this needs into a
// gitignored folder (VIEWER_DIR, node_modules there) and builds the run. Not part of the tests.
//
// The page (viewer/index.html) mounts Studio with the layout stored as "asmc-cbf" and opens the
// file through Studio's own "Remote file" data source, served here over HTTP with Range support
// (Studio's MCAP reader reads the file by ranges, as it does from a cloud bucket). Studio's
// console errors and the problems it lists are printed, so a layout that names a wrong topic
// or field shows up in the output as well as in the picture.

import { createReadStream, statSync, readFileSync } from "node:fs";
import { createServer } from "node:http";
import { createRequire } from "node:module";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));

function parseArgs(argv) {
  const args = {
    mcap: undefined,
    out: path.join(here, "screenshot.png"),
    viewerDir: process.env.VIEWER_DIR ?? path.join(here, ".viewer"),
    chromium: process.env.CHROMIUM ?? "/usr/bin/chromium",
    width: 1600,
    height: 900,
    // Seconds of log time (the run's simulated time, from 0) to play; default: to the end.
    playS: 1e9,
    theme: "light",
  };
  for (let i = 0; i < argv.length; i += 2) {
    const [flag, value] = [argv[i], argv[i + 1]];
    if (value === undefined) throw new Error(`${flag} needs a value`);
    switch (flag) {
      case "--mcap": args.mcap = value; break;
      case "--out": args.out = value; break;
      case "--play-s": args.playS = Number(value); break;
      case "--theme": args.theme = value; break;
      case "--width": args.width = Number(value); break;
      case "--height": args.height = Number(value); break;
      default: throw new Error(`unknown argument ${flag}`);
    }
  }
  if (args.mcap === undefined) throw new Error("--mcap RUN_DIR/run.mcap is required");
  if (!(args.playS >= 0)) throw new Error(`--play-s must be >= 0, got ${args.playS}`);
  return args;
}

const TYPES = {
  ".html": "text/html", ".js": "text/javascript", ".json": "application/json",
  ".wasm": "application/wasm", ".png": "image/png", ".ttf": "font/ttf",
};

// GET and HEAD for a fixed set of roots, with single "bytes=a-b" ranges.
function serve(routes) {
  return createServer((req, res) => {
    const url = new URL(req.url, "http://localhost");
    if (url.pathname === "/favicon.ico") {
      res.writeHead(204).end();
      return;
    }
    let file;
    for (const [prefix, dir] of routes) {
      if (url.pathname === prefix || url.pathname.startsWith(prefix.endsWith("/") ? prefix : prefix + "/")) {
        file = path.join(dir, decodeURIComponent(url.pathname.slice(prefix.length)));
        if (!file.startsWith(dir)) file = undefined;
        break;
      }
    }
    let stat;
    try {
      stat = file && statSync(file);
    } catch {
      stat = undefined;
    }
    if (!stat || !stat.isFile()) {
      console.log(`[server] 404 ${url.pathname}`);
      res.writeHead(404).end();
      return;
    }
    const headers = {
      "content-type": TYPES[path.extname(file)] ?? "application/octet-stream",
      "accept-ranges": "bytes",
      "access-control-allow-origin": "*",
    };
    let [start, end] = [0, stat.size - 1];
    const range = /^bytes=(\d*)-(\d*)$/.exec(req.headers.range ?? "");
    if (range) {
      if (range[1] === "") {
        start = Math.max(0, stat.size - Number(range[2]));
      } else {
        start = Number(range[1]);
        if (range[2] !== "") end = Math.min(end, Number(range[2]));
      }
      if (start > end) {
        res.writeHead(416, { "content-range": `bytes */${stat.size}` }).end();
        return;
      }
      headers["content-range"] = `bytes ${start}-${end}/${stat.size}`;
    }
    headers["content-length"] = end - start + 1;
    res.writeHead(range ? 206 : 200, headers);
    if (req.method === "HEAD" || stat.size === 0) {
      res.end();
      return;
    }
    createReadStream(file, { start, end }).pipe(res);
  });
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  const mcap = path.resolve(args.mcap);
  statSync(mcap);
  const viewerDir = path.resolve(args.viewerDir);
  const require = createRequire(path.join(viewerDir, "package.json"));
  const { chromium } = require("playwright-core");
  const studioVersion = JSON.parse(
    readFileSync(path.join(viewerDir, "node_modules/@foxglove/studio-base/package.json"), "utf8"),
  ).version;

  const server = serve([
    ["/node_modules/", path.join(viewerDir, "node_modules")],
    ["/layout.json", path.join(here, "layout.json")],
    ["/run.mcap", mcap],
    ["/", path.join(here, "viewer")],
  ]);
  await new Promise((resolve) => server.listen(0, "127.0.0.1", resolve));
  const base = `http://127.0.0.1:${server.address().port}`;

  const browser = await chromium.launch({
    executablePath: args.chromium,
    // WebGL without a GPU: SwiftShader.
    args: ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
  });
  try {
    const page = await browser.newPage({ viewport: { width: args.width, height: args.height } });
    page.on("console", (msg) => {
      if (msg.type() === "error" || msg.type() === "warning") {
        console.log(`[studio ${msg.type()}] ${msg.text().slice(0, 400)}`);
      }
    });
    page.on("pageerror", (err) => console.log(`[studio pageerror] ${err.message}`));
    page.on("crash", () => console.log("[studio] page crashed"));
    const query = new URLSearchParams({
      ds: "remote-file",
      "ds.url": `${base}/run.mcap`,
      layoutId: "asmc-cbf",
      theme: args.theme,
    });
    await page.goto(`${base}/index.html?${query}`);
    await page.waitForFunction(() => document.body.hasAttribute("data-host-error") ||
      document.querySelector('[data-testid="PlaybackTime-text"] input') !== null, undefined, { timeout: 120_000 });
    const hostError = await page.getAttribute("body", "data-host-error");
    if (hostError) throw new Error(`viewer page failed: ${hostError}`);
    console.log(`Foxglove Studio ${studioVersion} loaded ${mcap}`);
    await playFor(page, args.playS);
    await page.screenshot({ path: args.out, timeout: 180_000 });
    console.log(`wrote ${args.out}`);
  } finally {
    await browser.close();
    server.close();
  }
}

// Closes the data-source sidebar, plays from the start until the timeline shows playS
// seconds of log time (or the end), then pauses. Playing, not seeking, so that the 3D panel
// has every /scene/driven message (a seek hands panels only the latest one per topic).
async function playFor(page, playS) {
  const sidebarTab = page.locator('[data-sidebar-key][aria-selected="true"]');
  if ((await sidebarTab.count()) > 0) await sidebarTab.first().click();
  await page.waitForTimeout(3000);
  if (playS === 0) return;
  const now = () =>
    page.evaluate(() => document.querySelector('[data-testid="PlaybackTime-text"] input')?.value);
  // Space is Studio's play/pause key.
  await page.keyboard.press("Space");
  const deadline = Date.now() + (Math.min(playS, 600) * 4 + 120) * 1000;
  for (let last; ; ) {
    await page.waitForTimeout(500);
    const t = await now();
    if (process.env.DEBUG) console.log(`[debug] playback at ${t}`);
    if (t === last) break; // stopped at the end of the file
    if (parseFloat(t) >= playS) {
      await page.keyboard.press("Space");
      break;
    }
    if (Date.now() > deadline) throw new Error(`playback did not reach ${playS} s (at ${t})`);
    last = t;
  }
  await page.waitForTimeout(2000);
  console.log(`paused at ${await now()} s`);
}

main().catch((err) => {
  console.error(err);
  process.exit(1);
});
