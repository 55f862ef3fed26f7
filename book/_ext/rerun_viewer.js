// Loader of the rerun web viewer for the tpf book (see rerun_viewer.py beside this file).
// Runs only when the page is served over HTTP (a module script does not load from file://).
// On a button press it imports the viewer module of the rerun-notebook package, whose
// render({model, el}) draws the viewer into an element, with a minimal stand-in for the
// notebook widget's model: the recording's URL, the size and the panels; no messages.
const here = new URL(".", import.meta.url);

function stylesheet() {
  if (document.querySelector("link[data-tpf-rerun]")) return;
  const link = document.createElement("link");
  link.rel = "stylesheet";
  link.href = new URL("widget.css", here).href;
  link.dataset.tpfRerun = "";
  document.head.append(link);
}

function model(values) {
  return {
    get: (key) => values[key],
    set: () => {},
    on: () => {},
    off: () => {},
    send: () => {},
    save_changes: () => {},
  };
}

for (const box of document.querySelectorAll(".tpf-rerun")) {
  const button = box.querySelector(".tpf-rerun-load");
  const status = box.querySelector(".tpf-rerun-status");
  const target = box.querySelector(".tpf-rerun-viewer");
  const rrd = new URL(box.dataset.rrd, document.baseURI).href;
  status.textContent = "Press the button to load the viewer and the recording.";
  button.hidden = false;
  button.addEventListener("click", async () => {
    button.disabled = true;
    status.textContent = "Loading the viewer and the recording ...";
    box.dataset.state = "loading";
    try {
      stylesheet();
      const widget = (await import(new URL("widget.js", here).href)).default;
      target.style.width = "100%";
      widget.render({
        model: model({
          _url: rrd,
          _width: "auto",
          _height: Number(box.dataset.height) || 640,
          _panel_states: { top: "expanded", blueprint: "collapsed", selection: "collapsed", time: "collapsed" },
          _fallback_token: null,
          _theme: null,
        }),
        el: target,
      });
      box.dataset.state = "started";
      status.textContent = "The viewer shows " + rrd.split("/").pop() +
        ": drag on a plot to zoom, double-click to reset.";
    } catch (err) {
      box.dataset.state = "failed";
      status.textContent = "The viewer could not be loaded: " + err;
      button.disabled = false;
    }
  });
}
