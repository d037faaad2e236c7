// Builds the live dashboard into dist/ (committed; the daemon embeds it with include_str!).
// Reproducible: pinned esbuild, no timestamps, no source maps, fixed output names.
import { build } from 'esbuild';
import { copyFileSync, mkdirSync, readFileSync, writeFileSync } from 'node:fs';

mkdirSync('dist', { recursive: true });
await build({
  entryPoints: ['src/main.js'],
  bundle: true,
  minify: true,
  format: 'iife',
  target: ['chrome100', 'firefox100', 'safari15'],
  legalComments: 'eof',
  outfile: 'dist/app.js',
  logLevel: 'warning',
});
// uPlot's own stylesheet first, then ours
const css = readFileSync('node_modules/uplot/dist/uPlot.min.css', 'utf8') + '\n' + readFileSync('src/style.css', 'utf8');
writeFileSync('dist/app.css', css);
copyFileSync('src/index.html', 'dist/index.html');
