// spoolbench live dashboard: plots the daemon's decimated live samples (WebSocket /live/ws,
// JSON `LiveMsg`s of daemon/src/bench/live.rs) and starts/stops runs through the control API
// the CLI uses (POST /runs, POST /runs/stop, GET /status).
//
// The credential: the daemon's token comes in the URL fragment (`#token=...`, printed by
// `spoolbench ctl dashboard`; a fragment is never sent to a server), is moved to this tab's
// sessionStorage (other sites' pages cannot read it) and removed from the address bar, and is
// presented as `Authorization: Bearer` on API requests and as a WebSocket subprotocol entry
// (browsers cannot set headers on a WebSocket). Without it the page is a read-only view.
import uPlot from 'uplot';

/** Bench time kept on screen, s. */
const WINDOW_S = 10;
/** The hub sends at most 1 kHz, so a window never holds more than this many samples. */
const MAX_POINTS = WINDOW_S * 1000 + 1;
const STATUS_POLL_MS = 1000;
const RECONNECT_MS = 1000;

const $ = (id) => document.getElementById(id);

const TOKEN_KEY = 'spoolbench.token';
/** The live stream's subprotocol, and the prefix of the entry that carries the token. */
const LIVE_PROTOCOL = 'spoolbench.live.v1';
const TOKEN_PROTOCOL_PREFIX = 'spoolbench.token.';

/** The daemon's token from the URL fragment (then moved out of it) or this tab's storage. */
function takeToken() {
  const m = /(?:^#|&)token=([0-9a-f]{64})(?:&|$)/.exec(location.hash);
  if (m) {
    sessionStorage.setItem(TOKEN_KEY, m[1]);
    history.replaceState(null, '', location.pathname + location.search);
  }
  return sessionStorage.getItem(TOKEN_KEY);
}
let token = takeToken();

// The run's axes by name (the daemon's `run_started.axes`, the core's order); a sample's `axis`
// indexes them. One row per kept cycle: axis 0's sample opens it (with the loop's timing, one
// per cycle), the other axes' samples of that cycle fill their columns of it.
let axes = ['axis0'];
// column buffers, one per plotted quantity (null: no value, a gap in the plot)
const axisCols = () => ({ ref_mm: [], pos_mm: [], err_um: [], dist: [], cmd_v: [] });
const cols = {
  t: [], cycle: [], wake_us: [], exec_us: [], overruns: [], bus_pct: [], axis: [axisCols()],
};
const scaled = (v, k) => (v === null || v === undefined ? null : v * k);
/** Every column array, the per-axis ones included. */
const allCols = () => [
  cols.t, cols.cycle, cols.wake_us, cols.exec_us, cols.overruns, cols.bus_pct,
  ...cols.axis.flatMap((a) => Object.values(a)),
];

function fill(a, row, s) {
  a.ref_mm[row] = scaled(s.ref_position_m, 1e3);
  a.pos_mm[row] = scaled(s.position_m, 1e3);
  a.err_um[row] = scaled(s.error_m, 1e6);
  a.dist[row] = s.disturbance_est_m_s3;
  a.cmd_v[row] = s.pilot_command_v;
}

/** Adds one sample; false when it is of an axis (1..) whose cycle has no row (left out). */
function push(s) {
  const axis = s.axis ?? 0;
  if (axis >= cols.axis.length) return false;
  if (axis === 0) {
    cols.t.push(s.t_s);
    cols.cycle.push(s.cycle);
    cols.wake_us.push(s.wake_latency_us);
    cols.exec_us.push(s.exec_us);
    cols.overruns.push(s.overruns_total);
    cols.bus_pct.push(s.bus_load_pct);
    for (const a of cols.axis) for (const c of Object.values(a)) c.push(null);
    fill(cols.axis[0], cols.t.length - 1, s);
    return true;
  }
  // the cycle's row: the last one, or a little before it when batches interleave
  for (let row = cols.cycle.length - 1; row >= 0 && row >= cols.cycle.length - 64; row--) {
    if (cols.cycle[row] === s.cycle) {
      fill(cols.axis[axis], row, s);
      return true;
    }
  }
  return false;
}

function trim() {
  const t = cols.t;
  if (t.length === 0) return;
  const tMin = t[t.length - 1] - WINDOW_S;
  let n = 0;
  while (n < t.length && t[n] < tMin) n++;
  n = Math.max(n, t.length - MAX_POINTS);
  if (n > 0) for (const c of allCols()) c.splice(0, n);
}

function clear() {
  for (const c of allCols()) c.length = 0;
}

/** A y axis as wide as its longest tick label (a fixed width clips large values). */
function axisSize(self, values, axisIdx, cycleNum) {
  const a = self.axes[axisIdx];
  if (cycleNum > 1) return a._size;
  let size = a.ticks.size + a.gap + (a.labelSize || 0);
  const longest = (values || []).reduce((acc, v) => (String(v).length > acc.length ? String(v) : acc), '');
  if (longest !== '') {
    self.ctx.font = a.font[0];
    size += self.ctx.measureText(longest).width / devicePixelRatio;
  }
  return Math.ceil(Math.max(size, 40));
}
const axis = (label) => ({ label, labelSize: 18, size: axisSize });
/** Axis 1's strokes (axis 0 keeps the one-axis page's); further axes reuse them. */
const AXIS1 = { ref: '#c9a26b', pos: '#e36209', err: '#953800', dist: '#bf3989', cmd: '#0a3069' };
/** Series of one per-axis quantity: `of(i)` is axis i's series; named by axis when > 1. */
function perAxis(of) {
  return axes.flatMap((name, i) => of(i).map((s) => ({
    ...s,
    label: axes.length > 1 ? `${name} ${s.label}` : s.label,
    stroke: i === 0 ? s.stroke : (AXIS1[s.key] || s.stroke),
  })));
}
const axisData = (key) => cols.axis.map((a) => a[key]);
/** The plots of the run's axes: the per-axis quantities carry one series per axis. */
const plotsFor = () => [
  {
    title: 'Reference vs position', y: 'mm',
    series: perAxis(() => [
      { key: 'ref', label: 'reference, mm', stroke: '#9aa4b2', width: 2, dash: [6, 4] },
      { key: 'pos', label: 'position, mm', stroke: '#1f6feb' },
    ]),
    data: () => [cols.t, ...cols.axis.flatMap((a) => [a.ref_mm, a.pos_mm])],
  },
  {
    title: 'Tracking error e = y − x1d (signed: the sample of largest |e| per window)', y: 'µm',
    series: perAxis(() => [{ key: 'err', label: 'error, µm', stroke: '#d1242f' }]),
    data: () => [cols.t, ...axisData('err_um')],
  },
  {
    title: 'Disturbance estimate x̂4', y: 'm/s³',
    series: perAxis(() => [{ key: 'dist', label: 'x̂4, m/s³', stroke: '#8250df' }]),
    data: () => [cols.t, ...axisData('dist')],
  },
  {
    title: 'Pilot command', y: 'V',
    series: perAxis(() => [{ key: 'cmd', label: 'command, V', stroke: '#1a7f37' }]),
    data: () => [cols.t, ...axisData('cmd_v')],
  },
  {
    title: 'Loop timing (window maxima)', y: 'µs',
    series: [
      { label: 'wake-up latency, µs', stroke: '#bf8700' },
      { label: 'execution, µs', stroke: '#0969da' },
      { label: 'overruns (total)', stroke: '#d1242f', scale: 'count' },
    ],
    extraAxes: [{ scale: 'count', side: 1, grid: { show: false }, label: 'overruns', labelSize: 18, size: axisSize }],
    data: () => [cols.t, cols.wake_us, cols.exec_us, cols.overruns],
  },
  {
    title: 'Bus load (1 Mbit/s, last 100 ms)', y: '%',
    series: [{ label: 'bus load, %', stroke: '#cf222e', fill: 'rgba(207,34,46,0.08)' }],
    data: () => [cols.t, cols.bus_pct],
  },
];

const PLOT_HEIGHT = 220;
/** The width a plot may take in its card: the card's content box (inside its padding). */
function innerWidth(card) {
  const cs = getComputedStyle(card);
  return Math.floor(card.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight));
}

const plots = [];
let resize = null;
/** (Re)builds the plots for the current `axes` (a run of other axes than the last one's). */
function makePlots() {
  const root = $('plots');
  if (resize) resize.disconnect();
  for (const { u } of plots) u.destroy();
  plots.length = 0;
  root.replaceChildren();
  const PLOTS = plotsFor();
  // every card first: a card's width is known only once the grid holds all of them (one card
  // alone spans the whole row, and a plot sized then would overflow into its neighbour)
  const cards = PLOTS.map((p) => {
    const card = document.createElement('div');
    card.className = 'plot';
    const h = document.createElement('h2');
    h.textContent = p.title;
    card.appendChild(h);
    root.appendChild(card);
    return card;
  });
  PLOTS.forEach((p, i) => {
    const card = cards[i];
    const opts = {
      width: innerWidth(card), height: PLOT_HEIGHT,
      scales: { x: { time: false } },
      series: [{ label: 't, s', value: (u, v) => (v == null ? '–' : v.toFixed(3)) }, ...p.series.map(({ key, ...s }) => ({ width: 1, ...s }))],
      axes: [{ label: 'bench time, s', labelSize: 18 }, axis(p.y), ...(p.extraAxes || [])],
      legend: { live: true },
      cursor: { drag: { x: false, y: false } },
    };
    const u = new uPlot(opts, p.data(), card);
    u.root.dataset.title = p.title;
    plots.push({ u, p, card });
  });
  // follow the card, whatever resizes it (window, grid reflow, zoom)
  resize = new ResizeObserver(() => {
    for (const { u, card } of plots) {
      const width = innerWidth(card);
      if (width > 0 && width !== u.width) u.setSize({ width, height: PLOT_HEIGHT });
    }
  });
  for (const card of cards) resize.observe(card);
}

// what the page received, for people and for the browser test
const live = {
  /** Whether the live socket is open. */
  connected: false,
  /** Whether the page holds the daemon's credential. */
  hasToken: () => token !== null,
  /** `samples`: kept cycles (axis 0's samples); `axisSamples`: per axis. */
  run: null, samples: 0, axisSamples: [0], batches: 0, lagged: 0, lastCycle: null,
  /** The axes the plots show, by name. */
  axes: () => axes.slice(),
  /** Per axis: [min, max] of the pilot commands its column holds. */
  pilotRange: () => cols.axis.map((a) => {
    const v = a.cmd_v.filter((x) => x != null && Number.isFinite(x));
    return [Math.min(...v), Math.max(...v)];
  }),
  /** Points currently held by the plots. */
  plotLength: () => (plots.length ? plots[0].u.data[0].length : 0),
  /** Per plot: its title and, per series, whether the plot holds a finite value of it. */
  /** Per plot: its title and the labels of its series (what its legend must name). */
  plotSeries: () => plots.map(({ u, p }) => ({ title: p.title, labels: u.series.slice(1).map((s) => s.label) })),
  plotsWithData: () => plots.map(({ u, p }) => ({
    title: p.title,
    series: u.data.slice(1).map((col) => col.some((v) => v != null && Number.isFinite(v))),
  })),
};
window.spoolbenchLive = live;

let dirty = false;
function redraw() {
  dirty = false;
  trim();
  for (const { u, p } of plots) u.setData(p.data());
  $('sample-count').textContent = String(live.samples);
  $('sample-count').dataset.count = String(live.samples);
  $('sample-count').dataset.plotLength = String(live.plotLength());
  $('lagged').textContent = String(live.lagged);
  $('lagged').dataset.count = String(live.lagged);
  if (cols.overruns.length) $('overruns').textContent = String(cols.overruns[cols.overruns.length - 1]);
}
function schedule() {
  if (!dirty) {
    dirty = true;
    requestAnimationFrame(redraw);
  }
}

function onMessage(m) {
  switch (m.type) {
    case 'run_started': {
      const runAxes = Array.isArray(m.axes) && m.axes.length ? m.axes : ['axis0'];
      if (!live.run || live.run.name !== m.name) {
        clear();
        live.samples = 0;
        live.axisSamples = runAxes.map(() => 0);
        live.batches = 0;
      }
      if (runAxes.join('\n') !== axes.join('\n')) {
        axes = runAxes;
        cols.axis = axes.map(() => axisCols());
        clear();
        live.axisSamples = axes.map(() => 0);
        makePlots();
      }
      live.run = m;
      const named = axes.length > 1 ? `, axes ${axes.join(' + ')}` : '';
      $('run-name').textContent = `${m.name} (case ${m.case}, ${m.controller}, ${m.rate_hz} Hz${named})`;
      $('decimation').textContent = String(m.decimation);
      schedule();
      break;
    }
    case 'samples':
      for (const s of m.samples) {
        if (!push(s)) continue;
        const axis = s.axis ?? 0;
        live.axisSamples[axis] = (live.axisSamples[axis] || 0) + 1;
        if (axis === 0) {
          live.samples += 1;
          live.lastCycle = s.cycle;
        }
      }
      live.batches += 1;
      schedule();
      break;
    case 'run_ended':
      note(`run ${m.name} ended: ${m.reason}`);
      schedule();
      break;
    case 'lagged':
      // this page fell behind the bench and the daemon dropped the oldest batches
      live.lagged += m.batches;
      schedule();
      break;
    default:
      break;
  }
}

let socket = null;
function connect() {
  const protocols = token ? [LIVE_PROTOCOL, TOKEN_PROTOCOL_PREFIX + token] : [LIVE_PROTOCOL];
  const ws = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/live/ws`, protocols);
  socket = ws;
  ws.onopen = () => {
    live.connected = true;
    $('bench').textContent = `connected to ${location.host}`;
  };
  ws.onmessage = (ev) => {
    try {
      onMessage(JSON.parse(ev.data));
    } catch (e) {
      console.error('bad live message', e);
    }
  };
  ws.onclose = () => {
    live.connected = false;
    $('bench').textContent = 'disconnected, retrying…';
    setTimeout(connect, RECONNECT_MS);
  };
}

function note(text, isError = false) {
  const el = $('message');
  el.textContent = text;
  el.className = isError ? 'error' : '';
}

const NO_TOKEN_NOTE = 'read-only view: to start and stop runs, open the URL that '
  + '`spoolbench ctl dashboard` prints (it carries the daemon\'s credential)';

/** Start/Stop need the credential: without it they are disabled and the page says why. */
function showAccess() {
  for (const id of ['start', 'stop']) {
    $(id).disabled = !token;
    $(id).title = token ? '' : NO_TOKEN_NOTE;
  }
  if (!token) note(NO_TOKEN_NOTE);
}

async function api(method, path, body) {
  const headers = body ? { 'content-type': 'application/json' } : {};
  if (token) headers.authorization = `Bearer ${token}`;
  const r = await fetch(path, { method, headers, body: body ? JSON.stringify(body) : undefined });
  const json = await r.json().catch(() => ({}));
  if (r.status === 401 && token) {
    // the daemon restarted (a new token at every start) or the URL was not its own
    sessionStorage.removeItem(TOKEN_KEY);
    token = null;
    showAccess();
  }
  if (!r.ok) throw new Error(`${r.status}: ${json.error || r.statusText}`);
  return json;
}

async function pollStatus() {
  try {
    const s = await api('GET', '/status');
    $('run-state').textContent = s.state;
    $('run-state').dataset.state = s.state;
    $('run-cycle').textContent = s.cycle == null ? '–' : String(s.cycle);
    if (s.current) $('run-name').dataset.current = s.current;
    const r = s.last_result;
    $('last-result').textContent = r
      ? `${r.name}: ${r.verdict}, max error ${Number(r.summary.max_err_pct).toFixed(2)} %`
      : '–';
    $('bench').textContent = `bench ${s.bench_id} · ${s.transport}`;
  } catch (e) {
    $('run-state').textContent = e.message.startsWith('401') ? 'needs the credential' : 'unreachable';
    delete $('run-state').dataset.state;
  }
  setTimeout(pollStatus, STATUS_POLL_MS);
}

function scenarioFromForm() {
  const num = (id) => Number($(id).value);
  const sc = {
    case: num('case'),
    controller: $('controller').value,
    rate_hz: num('rate_hz'),
    delay_periods: num('delay_periods'),
  };
  if ($('duration_s').value !== '') sc.duration_s = num('duration_s');
  if ($('name').value.trim() !== '') sc.name = $('name').value.trim();
  return sc;
}

function wireControls() {
  $('run-form').addEventListener('submit', async (ev) => {
    ev.preventDefault();
    try {
      const r = await api('POST', '/runs', scenarioFromForm());
      note(`started ${r.name} → ${r.mcap}`);
    } catch (e) {
      note(`start refused: ${e.message}`, true);
    }
  });
  $('stop').addEventListener('click', async () => {
    try {
      const r = await api('POST', '/runs/stop');
      note(`stopping ${r.stopping}`);
    } catch (e) {
      note(`stop refused: ${e.message}`, true);
    }
  });
}

// the URL with the credential opened in a tab that shows the page already: no reload happens
window.addEventListener('hashchange', () => {
  const had = token;
  token = takeToken();
  if (token && token !== had) {
    note('');
    showAccess();
    // reconnect the live stream with the credential (onclose reconnects)
    if (socket) socket.close();
  }
});

makePlots();
wireControls();
showAccess();
connect();
pollStatus();
