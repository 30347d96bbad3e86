// Runs an ONNX graph in ONNX Runtime (onnxruntime-node, CPU) on inputs read from .npy files and
// writes every output as OUTDIR/<output name>.npy; prints {name: shape} of the outputs as JSON.
//
//   node run_graph.mjs MODEL.onnx OUTDIR NAME=FILE.npy ... [--threads N]
//
// The .npy files are little-endian, C order, float32 ('<f4'), float64 ('<f8') or int64 ('<i8')
// (what numpy.save writes for those dtypes). Install: npm ci --prefix tests/onnx. Exit 2 on bad
// arguments, 1 when ONNX Runtime fails.
import { mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';

import ort from 'onnxruntime-node';

const TYPES = {
  '<f4': ['float32', Float32Array],
  '<f8': ['float64', Float64Array],
  '<i8': ['int64', BigInt64Array],
};

function usage(message) {
  console.error(`run_graph: ${message}\nusage: node run_graph.mjs MODEL.onnx OUTDIR NAME=FILE.npy ... [--threads N]`);
  process.exit(2);
}

function readNpy(path) {
  const bytes = readFileSync(path);
  if (bytes.length < 10 || bytes.toString('latin1', 0, 6) !== '\x93NUMPY') throw new Error(`${path}: not a .npy file`);
  const major = bytes[6];
  const headerLength = major === 1 ? bytes.readUInt16LE(8) : bytes.readUInt32LE(8);
  const start = major === 1 ? 10 : 12;
  const header = bytes.toString('latin1', start, start + headerLength);
  const descr = /'descr':\s*'([^']+)'/.exec(header)?.[1];
  const fortran = /'fortran_order':\s*(True|False)/.exec(header)?.[1];
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1];
  if (!(descr in TYPES) || fortran !== 'False' || shapeText === undefined)
    throw new Error(`${path}: unsupported .npy header ${header.trim()}`);
  const dims = shapeText.split(',').map((s) => s.trim()).filter((s) => s).map(Number);
  const [type, Typed] = TYPES[descr];
  const offset = start + headerLength;
  const count = dims.reduce((a, b) => a * b, 1);
  // Copied into an aligned buffer: the payload's offset in the file need not be a multiple of 8.
  const data = new Typed(count);
  new Uint8Array(data.buffer).set(bytes.subarray(offset, offset + count * Typed.BYTES_PER_ELEMENT));
  return new ort.Tensor(type, data, dims);
}

function writeNpy(path, tensor) {
  const descr = Object.entries(TYPES).find(([, [type]]) => type === tensor.type)?.[0];
  if (!descr) throw new Error(`output of type ${tensor.type} is not written by this script`);
  const shape = tensor.dims.length === 1 ? `(${tensor.dims[0]},)` : `(${tensor.dims.join(', ')})`;
  let header = `{'descr': '${descr}', 'fortran_order': False, 'shape': ${shape}, }`;
  header += ' '.repeat(63 - ((10 + header.length) % 64)) + '\n';  // the data starts on a multiple of 64
  const preamble = Buffer.alloc(10);
  preamble.write('\x93NUMPY', 0, 'latin1');
  preamble[6] = 1;
  preamble[7] = 0;
  preamble.writeUInt16LE(header.length, 8);
  const data = tensor.data;
  writeFileSync(path, Buffer.concat([preamble, Buffer.from(header, 'latin1'),
    Buffer.from(data.buffer, data.byteOffset, data.byteLength)]));
}

const positional = [];
let threads = 1;
const args = process.argv.slice(2);
for (let i = 0; i < args.length; ++i) {
  if (args[i] === '--threads') {
    threads = Number(args[++i]);
    if (!Number.isInteger(threads) || threads < 1) usage('--threads needs a positive integer');
  } else if (args[i] === '-h' || args[i] === '--help') {
    console.log('usage: node run_graph.mjs MODEL.onnx OUTDIR NAME=FILE.npy ... [--threads N]');
    process.exit(0);
  } else if (args[i].startsWith('-')) {
    usage(`unknown option '${args[i]}'`);
  } else {
    positional.push(args[i]);
  }
}
if (positional.length < 2) usage('needs MODEL.onnx and OUTDIR');
const [model, outdir, ...pairs] = positional;
const feeds = {};
for (const pair of pairs) {
  const eq = pair.indexOf('=');
  if (eq <= 0) usage(`'${pair}' is not NAME=FILE.npy`);
  feeds[pair.slice(0, eq)] = readNpy(pair.slice(eq + 1));
}

try {
  const session = await ort.InferenceSession.create(model, {
    executionProviders: ['cpu'],
    intraOpNumThreads: threads,
    interOpNumThreads: 1,
    graphOptimizationLevel: 'all',
  });
  const results = await session.run(feeds);
  mkdirSync(outdir, { recursive: true });
  const shapes = {};
  for (const name of session.outputNames) {
    writeNpy(join(outdir, `${name}.npy`), results[name]);
    shapes[name] = results[name].dims;
  }
  console.log(JSON.stringify(shapes));
} catch (e) {
  console.error(`run_graph: ${e.message ?? e}`);
  process.exit(1);
}
