// Link meshes on the viewer page: a small arm whose URDF gives its upper arm an STL box (written
// here, found through dse-view --mesh-path as package://meshbot/...), its base a mesh file that is
// missing and its forearm nothing. The page loads with no console error, draws the box in each
// group's arm (stats), notes the missing file, and the box's pixels are there: showing the meshes
// or capsules only renders different pixels, and back the same; a page of --no-meshes differs too;
// the box sits at its link's pose (FK of the test's joint values) times its visual origin.
//   ctest --preset release -R browser.meshes
import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, rmSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import { differingPixels, launch, noBrowser, openPage, run, scratch, screenshot, writeNpy } from './browser.mjs';

const tool = process.env.DSE_VIEW_TOOL;
const HORIZON = 16;

// A binary STL of the box [-sx/2, sx/2] x [-sy/2, sy/2] x [-sz/2, sz/2]: 12 triangles, counter-clockwise
// seen from outside.
function boxStl(sx, sy, sz) {
  const corner = (i) => [(i & 1 ? 0.5 : -0.5) * sx, (i & 2 ? 0.5 : -0.5) * sy, (i & 4 ? 0.5 : -0.5) * sz];
  const quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
  const triangles = quads.flatMap(([a, b, c, d]) => [[a, b, c], [a, c, d]]);
  const bytes = Buffer.alloc(84 + 50 * triangles.length);
  bytes.write('dse browser test box', 0, 'latin1');
  bytes.writeUInt32LE(triangles.length, 80);
  triangles.forEach((t, i) => {
    t.forEach((v, k) => corner(v).forEach((x, c) => bytes.writeFloatLE(x, 84 + 50 * i + 12 * (k + 1) + 4 * c)));
  });
  return bytes;
}

const URDF = `<?xml version="1.0"?>
<robot name="meshbot">
  <link name="base"><visual><geometry><mesh filename="package://meshbot/meshes/missing.stl"/></geometry></visual></link>
  <link name="shoulder"/>
  <link name="upper_arm">
    <visual><origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><mesh filename="package://meshbot/meshes/box.stl" scale="0.001 0.001 0.001"/></geometry></visual>
  </link>
  <link name="forearm"/>
  <link name="tip"/>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="shoulder"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-3.1" upper="3.1" effort="10" velocity="2"/></joint>
  <joint name="shoulder_pitch" type="revolute"><parent link="shoulder"/><child link="upper_arm"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="elbow_pitch" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="10" velocity="2"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="forearm"/><child link="tip"/><origin xyz="0 0 0.35"/></joint>
</robot>
`;

// `count` motions of the three joints about `home` (one sine each).
function motions(count, home, phase) {
  return Array.from({ length: count }, (_, i) => Array.from({ length: HORIZON }, (_, k) =>
    home.map((q, j) => q + 0.5 * Math.sin((2 * Math.PI * k) / (HORIZON - 1) + phase + i + j))));
}

describe('link meshes on the viewer page', { skip: noBrowser }, () => {
  let browser;
  let dir;
  let meshPage;
  let capsulePage;
  before(async () => {
    dir = scratch('meshes');
    mkdirSync(path.join(dir, 'packages', 'meshbot', 'meshes'), { recursive: true });
    mkdirSync(path.join(dir, 'urdf'));
    writeFileSync(path.join(dir, 'packages', 'meshbot', 'meshes', 'box.stl'), boxStl(120, 90, 400));  // mm
    const urdf = path.join(dir, 'urdf', 'meshbot.urdf');
    writeFileSync(urdf, URDF);
    writeNpy(path.join(dir, 'demos.npy'), motions(2, [0.3, 0.5, 0.6], 0));
    writeNpy(path.join(dir, 'rollouts.npy'), motions(3, [-0.4, 0.2, 1.0], 2));
    const args = ['--urdf', urdf, '--group', `demos=${path.join(dir, 'demos.npy')}`,
      '--group', `rollouts=${path.join(dir, 'rollouts.npy')}`];
    meshPage = path.join(dir, 'mesh.html');
    const said = run(tool, [...args, '--mesh-path', path.join(dir, 'packages'), '--title', 'meshbot', '--out',
      meshPage]);
    assert.match(said, /\(2 groups, 1 link meshes\)/);
    assert.match(said, /link base: visual 0: package:\/\/meshbot\/meshes\/missing\.stl: not found/);
    capsulePage = path.join(dir, 'capsules.html');
    run(tool, [...args, '--no-meshes', '--title', 'meshbot', '--out', capsulePage]);
    browser = await launch();
  });
  after(async () => {
    await browser?.close();
    rmSync(dir, { recursive: true, force: true });
  });

  test('the page draws the box in every arm and notes the missing mesh', async () => {
    const { page, errors } = await openPage(browser, meshPage);
    const stats = await page.evaluate(() => window.dseView.stats());
    assert.deepEqual(errors, []);
    assert.equal(stats.meshes, 1);
    assert.equal(stats.meshesDrawn, 2);  // one arm per group
    assert.equal(stats.meshTriangles, 12);
    assert.equal(stats.capsulesDrawn, 2 * 3);  // each arm: base-shoulder, shoulder-upper arm, forearm-tip
    assert.equal(stats.notes.length, 1);
    assert.match(stats.notes[0], /^base: visual 0: package:\/\/meshbot\/meshes\/missing\.stl: not found/);
    assert.match(await page.$eval('#dse-notes', (e) => e.textContent), /missing\.stl: not found/);
    assert.match(await page.$eval('#dse-robot', (e) => e.textContent), /· 1 mesh ·/);
    assert.equal(await page.$eval('#dse-mesh-row', (e) => e.hidden), false);
    await page.close();
  });

  test('the box is drawn at its link\'s pose times its visual origin, scaled', async () => {
    const { page, errors } = await openPage(browser, meshPage);
    const demos = motions(2, [0.3, 0.5, 0.6], 0);
    for (const [index, step] of [[0, 0], [1, 7], [1, 13]]) {
      await page.evaluate((i, k) => {
        window.dseView.pick(0, i);
        window.dseView.setStep(k);
      }, index, step);
      const pose = await page.evaluate(() => window.dseView.meshPose(0, 0));
      // The upper arm's frame: Rz(yaw) Ry(shoulder pitch) at (0, 0, 0.4); the box 0.2 up its z axis.
      const [yaw, pitch] = demos[index][step];
      const axisZ = [Math.cos(yaw) * Math.sin(pitch), Math.sin(yaw) * Math.sin(pitch), Math.cos(pitch)];
      const centre = axisZ.map((x, c) => 0.2 * x + (c === 2 ? 0.4 : 0));
      pose.position.forEach((x, c) => assert.ok(Math.abs(x - centre[c]) < 3e-4, `step ${step}: ${pose.position}`));
      // Rz(yaw) Ry(pitch) as a quaternion (x, y, z, w), up to sign.
      const [cy, sy, cp, sp] = [Math.cos(yaw / 2), Math.sin(yaw / 2), Math.cos(pitch / 2), Math.sin(pitch / 2)];
      const expected = [-sy * sp, cy * sp, sy * cp, cy * cp];
      const dot = expected.reduce((n, x, c) => n + x * pose.quaternion[c], 0);
      assert.ok(Math.abs(Math.abs(dot) - 1) < 1e-4, `step ${step}: ${pose.quaternion} against ${expected}`);
      pose.scale.forEach((x) => assert.ok(Math.abs(x - 0.001) < 1e-9));
      assert.equal(pose.visible, true);
    }
    await page.evaluate(() => window.dseView.setMeshes(false));
    assert.equal((await page.evaluate(() => window.dseView.meshPose(0, 0))).visible, false);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test('the box\'s pixels: meshes shown and capsules only differ, and the page without meshes too', async () => {
    const { page, errors } = await openPage(browser, meshPage);
    await page.evaluate(() => window.dseView.setStep(5));
    const meshes = await screenshot(page, { scene: true });
    await page.click('#dse-meshes');  // the panel's check box: capsules only
    const stats = await page.evaluate(() => window.dseView.stats());
    assert.equal(stats.meshesDrawn, 0);
    assert.equal(stats.capsulesDrawn, 2 * 4);
    const capsules = await screenshot(page, { scene: true });
    await page.evaluate(() => window.dseView.setMeshes(true));
    const again = await screenshot(page, { scene: true });
    const box = await differingPixels(browser, meshes, capsules);
    assert.ok(box > 1500, `the box covers ${box} pixels more or less than the capsule`);
    assert.ok((await differingPixels(browser, meshes, again)) < 20);
    await page.evaluate(() => window.dseView.setLayout('side'));
    const side = await screenshot(page);
    const out = process.env.DSE_TEST_OUT;
    if (out) writeFileSync(path.join(out, 'meshes.png'), Buffer.from(side, 'base64'));
    assert.deepEqual(errors, []);
    await page.close();

    const plain = await openPage(browser, capsulePage);
    const plainStats = await plain.page.evaluate(() => window.dseView.stats());
    assert.equal(plainStats.meshes, 0);
    assert.deepEqual(plainStats.notes, []);
    assert.equal(await plain.page.$eval('#dse-mesh-row', (e) => e.hidden), true);
    await plain.page.evaluate(() => window.dseView.setStep(5));
    assert.ok((await differingPixels(browser, meshes, await screenshot(plain.page, { scene: true }))) > 1500);
    assert.deepEqual(plain.errors, []);
    await plain.page.close();
  });
});
