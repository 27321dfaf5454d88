// Worker thread of the soak test: N /ws/live clients that count the poses of
// the check window [from, to) (server clock, t_us) and notice one out of
// order. A worker of their own keeps the 50 clients' reading off the
// scripted agents' timers (one event loop for both lags and looks like a
// slow client). Poses are recognised without a full JSON parse, for the same
// reason.
import { parentPort, workerData } from 'node:worker_threads';

const window = { from: 0, to: 0 };
const clients = [];
for (let i = 0; i < workerData.count; i++) {
  const ws = new WebSocket(`ws://127.0.0.1:${workerData.port}/ws/live`);
  const c = { total: 0, inWindow: 0, visible: 0, outOfOrder: 0, lastT: 0, closed: false, ws };
  ws.onmessage = (e) => {
    const text = e.data;
    if (typeof text !== 'string' || !text.includes('"type":"pose"')) return;
    const t = Number(/"t_us":(\d+)/.exec(text)?.[1]);
    c.total++;
    if (text.includes('"visible":true')) c.visible++;
    if (t < c.lastT) c.outOfOrder++;
    c.lastT = t;
    if (window.from && t >= window.from && t < window.to) c.inWindow++;
  };
  ws.onclose = () => { c.closed = true; };
  ws.onerror = () => {};
  clients.push(c);
}

parentPort.on('message', (m) => {
  if (m.type === 'window') Object.assign(window, m.window);
  if (m.type === 'progress') parentPort.postMessage({ type: 'progress', total: clients[0].total });
  if (m.type === 'report') {
    const counts = clients.map(({ ws, ...rest }) => rest);
    for (const c of clients) c.ws.close();
    parentPort.postMessage({ type: 'report', clients: counts });
  }
});
