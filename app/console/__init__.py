"""`semg console`: a viser web page over the live control loop.

- `runner`: the control-loop thread (fixed period, overrun count, jitter, history, snapshots).
- `lease`: which client drives.
- `actions`: what a page's controls may ask of the loop and the rig.
- `draw`, `panel`: pure helpers that turn a snapshot into scene geometry and panel text.
- `page`: the page's side panel and its UI thread, which refreshes the page from the runner's
  snapshots at the UI rate; `scene`: the shared top-down map; `controls`: each client's
  controls and the lease they follow; `training`, `session_panel`: the gestures and the
  record / replay folders.
- `app`: `ConsoleApp`, composing the rig, the loop, the runner and the page.
"""
