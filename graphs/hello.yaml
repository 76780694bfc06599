# The smallest useful graph: a value, a formula of it, and a running total
# fed back through a delayed wire (the only legal way to close a cycle).
#   flowgraph run graphs/hello.yaml
#   flowgraph run graphs/hello.yaml --set a.value=3 --ticks 10 --json
flowgraph: 1
name: hello
description: A value, a formula, and an accumulator with feedback.
nodes:
  a:     {type: core.value, params: {value: 2.0}}
  b:     {type: core.expression, params: {expr: "x * y + 1"}, in: {x: a.value, y: a.value}}
  acc:   {type: core.expression, params: {expr: "s + v"}, in: {v: b.result, s: {from: acc.result, delay: 1, initial: 0}}}
outputs: {result: b.result, total: acc.result}
run: {ticks: 1, rate: null}
