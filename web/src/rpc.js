// A JSON-RPC 2.0 client of cellvisord over the WebSocket at /api (docs/api.md), reconnecting
// after a lost link with a growing delay. Replies resolve the call's promise; `event` and `lagged`
// notifications go to the handlers.
export class Rpc {
  constructor({ onOpen, onClose, onEvent, onLagged }) {
    this.handlers = { onOpen, onClose, onEvent, onLagged };
    this.ws = null;
    this.nextId = 1;
    this.pending = new Map();
    this.retry = 500;
  }

  get connected() {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN;
  }

  connect() {
    const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/api";
    const ws = new WebSocket(url);
    this.ws = ws;
    ws.onopen = () => {
      this.retry = 500;
      this.handlers.onOpen();
    };
    ws.onmessage = (m) => {
      let msg;
      try {
        msg = JSON.parse(m.data);
      } catch {
        return;
      }
      if (msg.id !== undefined && msg.id !== null && this.pending.has(msg.id)) {
        const p = this.pending.get(msg.id);
        this.pending.delete(msg.id);
        if (msg.error) p.reject(msg.error);
        else p.resolve(msg.result);
      } else if (msg.method === "event") {
        this.handlers.onEvent(msg.params);
      } else if (msg.method === "lagged") {
        this.handlers.onLagged(msg.params);
      }
    };
    ws.onclose = () => {
      for (const p of this.pending.values()) p.reject({ code: 0, message: "connection closed" });
      this.pending.clear();
      const delay = this.retry;
      this.retry = Math.min(this.retry * 2, 5000);
      this.handlers.onClose(delay);
      setTimeout(() => this.connect(), delay);
    };
  }

  call(method, params) {
    return new Promise((resolve, reject) => {
      if (!this.connected) return reject({ code: 0, message: "not connected" });
      const id = this.nextId++;
      this.pending.set(id, { resolve, reject });
      const msg = { jsonrpc: "2.0", id, method };
      if (params !== undefined) msg.params = params;
      this.ws.send(JSON.stringify(msg));
    });
  }
}
