# A time-driven graph: a timer drives a sine wave and a running mean (feedback
# through a delayed wire); every tick is printed and appended to a CSV log.
#   flowgraph run graphs/wave_log.yaml              (50 ticks at 50 Hz, one second)
#   flowgraph run graphs/wave_log.yaml --set wave.freq=2 --ticks 100
flowgraph: 1
name: wave_log
description: Timer -> sine wave -> running mean -> CSV log.
nodes:
  clock: {type: core.timer}
  wave:
    type: core.expression
    params: {expr: "amp * sin(2 * pi * freq * t)", amp: 1.0, freq: 1.0}
    in: {t: clock.elapsed}
  mean:
    type: core.expression
    doc: running mean of the wave over the ticks so far
    params: {expr: "m + (w - m) / n"}
    in: {w: wave.result, n: clock.ticks, m: {from: mean.result, delay: 1, initial: 0.0}}
  show: {type: core.print, params: {label: wave, format: "+.3f"}, in: {value: wave.result}}
  log:
    type: core.csv_write
    params: {path: out/wave_log.csv, header: [t, wave, mean], overwrite: true}
    in: {values: row.result}
  row: {type: core.expression, params: {expr: "[t, w, m]"}, in: {t: clock.elapsed, w: wave.result, m: mean.result}}
outputs: {t: clock.elapsed, wave: wave.result, mean: mean.result, rows: log.rows}
run: {ticks: 50, rate: 50}
