# The n = 3 spine relaxed under its three tendons (static equilibrium).
#   tensegrity.spine -> form-finding (prestressed equilibrium, rest lengths)
#   -> goals of every member + exact supports at the base plate
#   -> three tendons from the base plate to the top plate through the middle plate's eyelets,
#      shortened by dL (the winders' action)
#   -> solver.relax (static: Newton on the energy) -> strains per member printed as a table.
#   flowgraph run graphs/spine_relax.yaml
#   flowgraph run graphs/spine_relax.yaml --set tendons.dL=[-0.006,0,0]
flowgraph: 1
name: spine_relax
description: The n = 3, m = 3 spine, three tendons shortened, relaxed to equilibrium; strains per cable.
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form:
    type: formfinding.adaptive_force_density
    doc: prestressed self-equilibrium; sets rest lengths from each member's EA
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  members:
    type: goals.from_structure
    doc: cables and struts as goals, the base plate held exactly
    in: {structure: form.result}
  tendons:
    type: goals.tendon
    doc: tendon i runs A{i}0 -> eyelet -> B{i}1; EA of a 0.5 mm nylon line
    params:
      paths: [[A00, A21, B01], [A10, A01, B11], [A20, A11, B21]]
      dL: [-0.004, -0.002, 0.0]
      EA: 500.0
    in: {structure: form.result}
  goals: {type: goals.merge, params: {count: 2}, in: {goals1: members.goals, goals2: tendons.goal}}
  relax:
    type: solver.relax
    params: {mode: static}
    in: {structure: form.result, goals: goals.goals}
  show: {type: core.print, params: {label: "relaxed spine"}, in: {value: relax.table}}
outputs:
  points: relax.points
  strains: relax.strains
  forces: relax.forces
  tendon_rest_lengths: tendons.rest_lengths
  converged: relax.converged
  iterations: relax.iterations
  residual: relax.residual
  reactions: relax.reactions
run: {ticks: 1}
