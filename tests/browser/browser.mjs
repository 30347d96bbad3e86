// What the browser tests share: Debian's chromium, headless, driven by puppeteer-core (installed by
// `npm ci` into the build tree from tests/browser/package-lock.json; no browser is ever
// downloaded), pages opened from file://, their console errors, screenshots decoded and compared,
// and trajectory files written as .npy for the tools.
//
// The environment (tests/browser/CMakeLists.txt sets it): DSE_BROWSER_MODULES, the node_modules
// holding puppeteer-core; DSE_CHROMIUM, the browser (default /usr/bin/chromium); DSE_TEST_OUT, a
// scratch folder.
import { createRequire } from 'node:module';
import { existsSync, mkdirSync, mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

// CMake's find_program says DSE_CHROMIUM-NOTFOUND when chromium was missing at configure time: then
// Debian's path, should it have been installed since.
const configured = process.env.DSE_CHROMIUM;
export const chromium = configured && !configured.endsWith('-NOTFOUND') ? configured : '/usr/bin/chromium';
// A test's `skip` option: a reason when there is no browser (ctest reports the test skipped).
export const noBrowser = existsSync(chromium)
  ? false
  : `chromium is not installed (${chromium}; Debian: apt-get install chromium)`;

export function scratch(name) {
  const root = process.env.DSE_TEST_OUT || tmpdir();
  mkdirSync(root, { recursive: true });
  return mkdtempSync(path.join(root, name + '-'));
}

// The flags that render WebGL headless as root on a machine without a GPU: SwiftShader, the
// software rasteriser chromium ships, opted into explicitly; no network of chromium's own.
export async function launch() {
  const modules = process.env.DSE_BROWSER_MODULES;
  if (!modules) throw new Error('DSE_BROWSER_MODULES is not set (run the tests through ctest)');
  const puppeteer = createRequire(path.join(modules, 'noop.js'))('puppeteer-core');
  const profile = scratch('chromium-profile');
  const browser = await puppeteer.launch({
    executablePath: chromium,
    headless: true,
    userDataDir: profile,
    args: ['--no-sandbox', '--disable-gpu', '--enable-unsafe-swiftshader', '--use-angle=swiftshader',
      '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update',
      '--disable-sync', '--disable-dev-shm-usage'],
    defaultViewport: { width: 1000, height: 640 },
  });
  const close = browser.close.bind(browser);
  browser.close = async () => {
    await close();
    rmSync(profile, { recursive: true, force: true });
  };
  return browser;
}

// Opens `file` and waits for the viewer; `errors` collects the page's console errors and uncaught
// exceptions, and any request that leaves the file system (the page must need no network).
export async function openPage(browser, file) {
  const page = await browser.newPage();
  const errors = [];
  page.on('console', (m) => {
    if (m.type() === 'error') errors.push('console: ' + m.text());
  });
  page.on('pageerror', (e) => errors.push('exception: ' + e.message));
  page.on('request', (r) => {
    if (!r.url().startsWith('file:') && !r.url().startsWith('data:')) errors.push('network: ' + r.url());
  });
  await page.goto(pathToFileURL(file).href, { waitUntil: 'load' });
  await page.waitForFunction(() => window.dseView !== undefined, { timeout: 20000 });
  return { page, errors };
}

// How many pixels of two PNG screenshots differ by more than `tolerance` in a channel; decoded by
// the browser itself in a blank page.
export async function differingPixels(browser, a, b, tolerance = 24) {
  const page = await browser.newPage();
  try {
    return await page.evaluate(async (a, b, tolerance) => {
      const decode = async (png) => {
        const image = new Image();
        image.src = 'data:image/png;base64,' + png;
        await image.decode();
        const canvas = document.createElement('canvas');
        canvas.width = image.width;
        canvas.height = image.height;
        const context = canvas.getContext('2d');
        context.drawImage(image, 0, 0);
        return context.getImageData(0, 0, image.width, image.height).data;
      };
      const [x, y] = [await decode(a), await decode(b)];
      if (x.length !== y.length) return -1;
      let count = 0;
      for (let i = 0; i < x.length; i += 4)
        if (Math.abs(x[i] - y[i]) > tolerance || Math.abs(x[i + 1] - y[i + 1]) > tolerance ||
            Math.abs(x[i + 2] - y[i + 2]) > tolerance) ++count;
      return count;
    }, a, b, tolerance);
  } finally {
    await page.close();
  }
}

// A PNG screenshot as base64; `scene` keeps only the part right of the panel, where the 3-D scene is.
export const screenshot = (page, { scene = false } = {}) => page.screenshot({ encoding: 'base64', type: 'png',
  ...(scene ? { clip: { x: 320, y: 0, width: 680, height: 640 } } : {}) });

// `trajectories` (an array of trajectories, each an array of waypoints of dof joint values) as the
// .npy of shape (count, horizon, dof), float64, that the tools read.
export function writeNpy(file, trajectories) {
  const count = trajectories.length;
  const horizon = trajectories[0].length;
  const dof = trajectories[0][0].length;
  let header = `{'descr': '<f8', 'fortran_order': False, 'shape': (${count}, ${horizon}, ${dof}), }`;
  header += ' '.repeat(63 - ((10 + header.length) % 64)) + '\n';  // 10-byte prefix + header: a multiple of 64
  const prefix = Buffer.from([0x93, 0x4e, 0x55, 0x4d, 0x50, 0x59, 1, 0, header.length & 0xff, header.length >> 8]);
  const values = new Float64Array(trajectories.flat(2));
  if (values.length !== count * horizon * dof) throw new Error(`${file}: the trajectories are ragged`);
  writeFileSync(file, Buffer.concat([prefix, Buffer.from(header, 'latin1'), Buffer.from(values.buffer)]));
}

// Runs a program; its output on failure.
export function run(program, args, options = {}) {
  try {
    return execFileSync(program, args, { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'], ...options });
  } catch (e) {
    throw new Error(`${program} ${args.join(' ')} failed (${e.status}):\n${e.stdout}\n${e.stderr}`);
  }
}
