// Bundles viewer.js with three.js (esbuild, from the npm packages of package-lock.json) and inlines
// the bundle into page.html: the page template dse writes scenes into. Run by cmake/dseViewer.cmake
// in a build-tree copy of this folder after `npm ci`:
//   node bundle.mjs OUT.html
// Inline, because a page opened from file:// may load no script of its own folder as a module.
import { readFileSync, writeFileSync, renameSync } from 'node:fs';
import { build } from 'esbuild';

const out = process.argv[2];
if (!out || process.argv.length !== 3 || out.startsWith('-')) {
  console.error('usage: node bundle.mjs OUT.html   (bundles viewer.js into page.html)');
  process.exit(out === '--help' || out === '-h' ? 0 : 2);
}
const result = await build({
  entryPoints: ['viewer.js'],
  bundle: true,
  format: 'iife',
  minify: true,
  target: 'es2020',
  legalComments: 'none',
  write: false,
  logLevel: 'warning',
});
// A "</script" inside the code would end the inline script: escape it (the same text in a string,
// a regular expression or a comment).
const code = result.outputFiles[0].text.replace(/<\/script/gi, '<\\/script');
const page = readFileSync('page.html', 'utf8');
const marker = '<!--@DSE_VIEWER_BUNDLE@-->';
const dataMarker = '@DSE_VIEW_DATA@';
const count = (text, what) => text.split(what).length - 1;
if (count(page, marker) !== 1 || count(page, dataMarker) !== 1) {
  console.error(`page.html: needs ${marker} and ${dataMarker} once each`);
  process.exit(1);
}
if (count(code, dataMarker) !== 0) {
  console.error(`the bundle contains the data marker ${dataMarker}`);
  process.exit(1);
}
const three = JSON.parse(readFileSync('node_modules/three/package.json', 'utf8')).version;
const html = page.replace(marker, () => `<script>/* three.js ${three} (MIT), dse viewer */\n${code}</script>`);
writeFileSync(out + '.tmp', html);
renameSync(out + '.tmp', out);
console.log(`${out}: ${(html.length / 1024).toFixed(0)} KiB (three.js ${three})`);
