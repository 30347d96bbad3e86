// The viewer page (dse/view/view_page.hpp) in a real browser: pages that dse-view writes for the
// FR3 and for a three-link arm of its own URDF, opened from file:// in headless chromium. The page
// loads with no console error and no network request, draws one path per trajectory of the files,
// renders different pixels at two time steps and the same pixels at one, lays the groups side by
// side, shows a rollout's figures on hover, and its picker and play button work.
//   ctest --preset release -R browser.viewer
import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { rmSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { differingPixels, launch, noBrowser, openPage, run, scratch, screenshot, writeNpy } from './browser.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const tool = process.env.DSE_VIEW_TOOL;
const READY = [0, -Math.PI / 4, 0, -3 * Math.PI / 4, 0, Math.PI / 2, Math.PI / 4];
const HORIZON = 32;

// `count` smooth motions about `home`, each joint a sine of its own amplitude and phase (seeded).
function motions(count, home, seed) {
  let state = seed;
  const random = () => ((state = (state * 1103515245 + 12345) % 2147483648) / 2147483648);
  return Array.from({ length: count }, () => {
    const amplitude = home.map(() => 0.15 + 0.35 * random());
    const phase = home.map(() => 6.28 * random());
    return Array.from({ length: HORIZON }, (_, k) =>
      home.map((q, j) => q + amplitude[j] * (Math.sin((2 * Math.PI * k) / (HORIZON - 1) + phase[j]) -
        Math.sin(phase[j]))));
  });
}

const GROUPS = [['demos', 4], ['dse', 6], ['vanilla', 5]];
const pathError = (i) => 2 + 1.5 * i;  // the dse group's figures: path error [mm] of rollout i

describe('the viewer page', { skip: noBrowser }, () => {
  let browser;
  let dir;
  let fr3Page;
  let armPage;
  before(async () => {
    dir = scratch('viewer');
    const args = [];
    GROUPS.forEach(([name, count], g) => {
      writeNpy(path.join(dir, name + '.npy'), motions(count, READY, 11 + g));
      args.push('--group', `${name}=${path.join(dir, name + '.npy')}`);
    });
    writeFileSync(path.join(dir, 'dse.csv'), 'path error [mm],MMD-FK share\n' +
      Array.from({ length: 6 }, (_, i) => `${pathError(i)},${(i - 2) * 1e-4}\n`).join(''));
    fr3Page = path.join(dir, 'fr3.html');
    run(tool, [...args, '--figures', `dse=${path.join(dir, 'dse.csv')}`, '--title', 'FR3: demos and rollouts',
      '--out', fr3Page]);
    writeNpy(path.join(dir, 'arm.npy'), motions(3, [0, 0.4, 0.8], 5));
    writeNpy(path.join(dir, 'arm2.npy'), motions(2, [0.5, -0.3, 1.0], 6));
    armPage = path.join(dir, 'arm.html');
    run(tool, ['--urdf', path.join(here, 'three_links.urdf'), '--group', `demos=${path.join(dir, 'arm.npy')}`,
      '--group', `rollouts=${path.join(dir, 'arm2.npy')}`, '--out', armPage]);
    browser = await launch();
  });
  after(async () => {
    await browser?.close();
    rmSync(dir, { recursive: true, force: true });
  });

  test('the FR3 page loads with no console error and draws one path per trajectory', async () => {
    const { page, errors } = await openPage(browser, fr3Page);
    const stats = await page.evaluate(() => window.dseView.stats());
    assert.deepEqual(errors, []);
    assert.equal(stats.groups, 3);
    assert.equal(stats.trajectories, 15);
    assert.equal(stats.paths, 15);
    assert.equal(stats.arms, 3);
    assert.equal(stats.pointsPerStep, 9);  // fr3_link0, the 7 joints' links and the flange
    assert.equal(stats.steps, HORIZON);
    assert.equal(await page.$eval('#dse-title', (e) => e.textContent), 'FR3: demos and rollouts');
    await page.close();
  });

  test('two time steps render different pixels, one step the same pixels', async () => {
    const { page, errors } = await openPage(browser, fr3Page);
    await page.evaluate(() => window.dseView.setStep(0));
    const first = await screenshot(page, { scene: true });
    await page.evaluate(() => window.dseView.setStep(12));
    const later = await screenshot(page, { scene: true });
    await page.evaluate(() => window.dseView.setStep(0));
    const again = await screenshot(page, { scene: true });
    const moved = await differingPixels(browser, first, later);
    const same = await differingPixels(browser, first, again);
    assert.ok(moved > 2000, `the arms moved over ${moved} pixels`);
    assert.ok(same < 20, `step 0 drawn twice differs in ${same} pixels`);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test('the slider, play and pause move through the steps', async () => {
    const { page, errors } = await openPage(browser, fr3Page);
    await page.$eval('#dse-time', (e) => {
      e.value = '20';
      e.dispatchEvent(new Event('input'));
    });
    assert.equal(await page.evaluate(() => window.dseView.stats().step), 20);
    assert.equal(await page.$eval('#dse-step', (e) => e.textContent), `21 / ${HORIZON}`);
    await page.click('#dse-play');
    await page.waitForFunction(() => window.dseView.stats().step !== 20, { timeout: 5000 });
    assert.equal(await page.evaluate(() => window.dseView.stats().playing), true);
    await page.click('#dse-play');
    assert.equal(await page.evaluate(() => window.dseView.stats().playing), false);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test('side by side moves the groups apart, overlaid brings them back', async () => {
    const { page, errors } = await openPage(browser, fr3Page);
    const overlaid = await screenshot(page);
    await page.select('#dse-layout', 'side');
    assert.equal(await page.evaluate(() => window.dseView.stats().layout), 'side');
    const side = await screenshot(page);
    const labels = await page.$$eval('.dse-label', (all) => all.filter((l) => !l.hidden).map((l) => l.textContent));
    assert.deepEqual(labels, ['demos', 'dse', 'vanilla']);
    await page.select('#dse-layout', 'overlay');
    const back = await screenshot(page);
    assert.ok((await differingPixels(browser, overlaid, side)) > 5000);
    assert.ok((await differingPixels(browser, overlaid, back)) < 20);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test('hovering a rollout\'s path shows its figures; clicking it picks it', async () => {
    const { page, errors } = await openPage(browser, fr3Page);
    await page.select('#dse-layout', 'side');  // the dse group's paths apart from the others
    // Hover a dse rollout's flange at the waypoint farthest, on the screen, from every other path's.
    const { i, point } = await page.evaluate(() => {
      const v = window.dseView;
      const { groups, steps } = v.stats();
      const sizes = [4, 6, 5].slice(0, groups);
      const all = sizes.flatMap((n, g) => Array.from({ length: n }, (_, t) =>
        Array.from({ length: steps }, (_, k) => ({ g, t, ...v.screenPoint(g, t, k) }))).flat());
      let best = { isolation: -1 };
      for (const p of all.filter((p) => p.g === 1)) {
        const isolation = Math.min(...all.filter((q) => q.g !== p.g || q.t !== p.t)
          .map((q) => Math.hypot(p.x - q.x, p.y - q.y)));
        if (isolation > best.isolation) best = { isolation, i: p.t, point: { x: p.x, y: p.y } };
      }
      return best;
    });
    await page.mouse.move(point.x, point.y);
    const tooltip = await page.evaluate(() => window.dseView.tooltip());
    assert.match(tooltip, new RegExp(`^dse · dse ${i}\\n`));
    assert.match(tooltip, new RegExp(`path error \\[mm\\]: ${pathError(i)}\\n`));
    assert.match(tooltip, /MMD-FK share: /);
    assert.equal(await page.$eval('#dse-tooltip', (e) => e.hidden), false);
    await page.mouse.click(point.x, point.y);
    assert.deepEqual(await page.evaluate(() => window.dseView.stats().picked), { group: 1, index: i });
    assert.match(await page.$eval('#dse-picked', (e) => e.textContent), new RegExp(`dse · dse ${i}`));
    assert.deepEqual(errors, []);
    await page.close();
  });

  test('the trajectory picker animates the chosen group and index', async () => {
    const { page, errors } = await openPage(browser, fr3Page);
    await page.evaluate(() => window.dseView.setStep(15));
    const before = await screenshot(page, { scene: true });
    await page.select('#dse-group', '2');
    await page.$eval('#dse-index', (e) => {
      e.value = '3';
      e.dispatchEvent(new Event('change'));
    });
    assert.deepEqual(await page.evaluate(() => window.dseView.stats().picked), { group: 2, index: 3 });
    assert.match(await page.$eval('#dse-picked', (e) => e.textContent), /^vanilla · vanilla 3/);
    assert.ok((await differingPixels(browser, before, await screenshot(page, { scene: true }))) > 500);
    await page.$eval('#dse-index', (e) => {
      e.value = '99';  // beyond the group's 5 trajectories: its last
      e.dispatchEvent(new Event('change'));
    });
    assert.deepEqual(await page.evaluate(() => window.dseView.stats().picked), { group: 2, index: 4 });
    assert.deepEqual(errors, []);
    await page.close();
  });

  test('a three-link arm of its own URDF renders', async () => {
    const { page, errors } = await openPage(browser, armPage);
    const stats = await page.evaluate(() => window.dseView.stats());
    assert.equal(stats.pointsPerStep, 5);  // base, shoulder, upper arm, forearm, tip
    assert.equal(stats.paths, 5);
    assert.equal(stats.groups, 2);
    assert.match(await page.$eval('#dse-robot', (e) => e.textContent), /^base -> tip/);
    // The arms and paths are what is drawn: hiding both groups clears their pixels.
    const shown = await screenshot(page, { scene: true });
    await page.evaluate(() => window.dseView.setStep(20));
    const later = await screenshot(page, { scene: true });
    assert.ok((await differingPixels(browser, shown, later)) > 1000);
    for (const box of await page.$$('#dse-legend input')) await box.click();
    assert.equal(await page.evaluate(() => window.dseView.stats().paths), 0);
    const hidden = await screenshot(page, { scene: true });
    assert.ok((await differingPixels(browser, later, hidden)) > 3000);
    assert.deepEqual(errors, []);
    await page.close();
  });
});
