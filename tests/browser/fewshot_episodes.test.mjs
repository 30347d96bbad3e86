// A user's recorded demonstrations to the viewer page: a robomimic HDF5 file of 10 episodes of
// different lengths (make_episodes.py, through h5py), `python3 -m dse.convert_episodes` to the
// .npy dse-fewshot reads, dse-fewshot --view with a prior dataset and a reference, trained for a
// few steps only, and its view.html in headless chromium: no console error, one path per
// trajectory (10 demos, 6 rollouts of each of the 5 methods, 6 reference trajectories), and each
// rollout's figures, whose MMD-FK shares add up to its method's MMD-FK in report.md. Its screenshot
// is the README's: <build>/tests/browser/out/viewer.png, copied to DSE_README_SCREENSHOT when set
// (DSE_README_SCREENSHOT=$PWD/docs/images/viewer.png ctest --preset release -R browser.fewshot).
//   ctest --preset release -R browser.fewshot_episodes
import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { copyFileSync, readFileSync, rmSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launch, noBrowser, openPage, run, scratch } from './browser.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const python = process.env.DSE_PYTHON || 'python3';
const ROLLOUTS = 6;

describe('a robomimic file through dse-fewshot to the viewer page', { skip: noBrowser }, () => {
  let browser;
  let dir;
  let noH5py = false;
  before(async () => {
    dir = scratch('fewshot-episodes');
    const made = run(python, [path.join(here, 'make_episodes.py'), dir]);
    if (made.includes('python3-h5py is not installed')) {
      noH5py = made.trim();
      return;
    }
    const converted = run(python, ['-m', 'dse.convert_episodes', path.join(dir, 'demo.hdf5'), 'robot0_joint_pos',
      '--horizon', '32', '--out', path.join(dir, 'demos.npy')]);
    assert.match(converted, /10 episodes of 20-47 samples, resampled in time to 32 waypoints of 7 joints/);
    run(process.env.DSE_FEWSHOT_TOOL, ['--demos', path.join(dir, 'demos.npy'), '--prior', path.join(dir, 'prior.npy'),
      '--reference', path.join(dir, 'reference.npy'), '--steps', '100', '--few-shot-steps', '50',
      '--fine-tune-steps', '0', '10', '--rollouts', String(ROLLOUTS), '--inference-steps', '4', '--cache', '',
      '--view', '--out', path.join(dir, 'out')]);
    browser = await launch();
  });
  after(async () => {
    await browser?.close();
    rmSync(dir, { recursive: true, force: true });
  });

  test('the page loads with no console error and draws every trajectory', async (t) => {
    if (noH5py) return t.skip(noH5py);
    const { page, errors } = await openPage(browser, path.join(dir, 'out', 'view.html'));
    const stats = await page.evaluate(() => window.dseView.stats());
    assert.deepEqual(errors, []);
    assert.equal(stats.groups, 7);
    assert.equal(stats.trajectories, 10 + 5 * ROLLOUTS + 6);
    assert.equal(stats.paths, stats.trajectories);
    assert.equal(stats.pointsPerStep, 9);
    const names = await page.$$eval('#dse-group option', (all) => all.map((o) => o.textContent));
    assert.deepEqual(names, ['demos', 'vanilla', 'trained', 'fine-tuned', 'dse', 'bound', 'reference']);
    await page.close();
  });

  test('each rollout\'s MMD-FK shares add up to its method\'s MMD-FK in the report', async (t) => {
    if (noH5py) return t.skip(noH5py);
    const { page } = await openPage(browser, path.join(dir, 'out', 'view.html'));
    const sums = await page.evaluate(() => {
      const scene = JSON.parse(document.getElementById('dse-view-data').textContent);
      return scene.groups.filter((g) => g.name !== 'demos' && g.name !== 'reference').map((g) =>
        g.trajectories.reduce((s, tr) => s + tr.figures.find(([n]) => n === 'MMD-FK share')[1], 0));
    });
    await page.close();
    const report = readFileSync(path.join(dir, 'out', 'report.md'), 'utf8');
    const reported = [...report.matchAll(/^\| [^|]+ \| (-?\d+\.\d{4}) \|/gm)].map((m) => Number(m[1]));
    assert.equal(reported.length, 5, report);
    sums.forEach((sum, i) => assert.ok(Math.abs(sum - reported[i]) < 2e-4, `method ${i}: ${sum} vs ${reported[i]}`));
  });

  test('the README\'s screenshot: demos, DSE and the bound beside the reference', async (t) => {
    if (noH5py) return t.skip(noH5py);
    const { page, errors } = await openPage(browser, path.join(dir, 'out', 'view.html'));
    await page.select('#dse-layout', 'side');
    for (const name of ['vanilla', 'trained', 'fine-tuned']) {
      const index = ['demos', 'vanilla', 'trained', 'fine-tuned', 'dse', 'bound', 'reference'].indexOf(name);
      await page.click(`#dse-legend li:nth-child(${index + 1}) input`);
    }
    const stats = await page.evaluate(() => window.dseView.stats());
    assert.equal(stats.paths, 10 + 2 * ROLLOUTS + 6);  // the hidden groups' paths are not drawn
    await page.evaluate(() => {
      window.dseView.pick(4, 0);
      window.dseView.setStep(14);
    });
    const labels = await page.$$eval('.dse-label', (all) => all.filter((l) => !l.hidden).map((l) => l.textContent));
    assert.deepEqual(labels, ['demos', 'dse', 'bound', 'reference']);
    const file = path.join(process.env.DSE_TEST_OUT || dir, 'viewer.png');
    await page.screenshot({ path: file, type: 'png' });
    if (process.env.DSE_README_SCREENSHOT) copyFileSync(file, process.env.DSE_README_SCREENSHOT);
    assert.deepEqual(errors, []);
    await page.close();
  });
});
