# The paper's three-layer tensegrity spine (n = 3, m = 3): design -> form-finding -> stability.
# Prints the stability report, writes the equilibrium structure as JSON and a GLB mesh (any viewer).
#   flowgraph run graphs/spine_formfinding.yaml
#   flowgraph run graphs/spine_formfinding.yaml --set spine.m=6 --set form.prestress=0.5
flowgraph: 1
name: spine_formfinding
description: Build the n = 3 spine, find its self-equilibrium, check super-stability, save it.
nodes:
  spine:
    type: tensegrity.spine
    params: {n: 3, m: 3, radius: 0.05, layer_height: 0.05}
  form:
    type: formfinding.adaptive_force_density
    doc: one force density per member class; the largest cable force is the prestress
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  stability:
    type: formfinding.stability
    in: {structure: form.result}
  report: {type: core.print, params: {label: stability}, in: {value: stability.report}}
  info: {type: structure.info, in: {structure: form.result}}
  summary: {type: core.print, params: {label: structure}, in: {value: info.summary}}
  json: {type: structure.save, params: {path: out/spine.json}, in: {structure: form.result}}
  mesh: {type: structure.export_mesh, params: {path: out/spine.glb}, in: {structure: form.result}}
outputs:
  super_stable: stability.super_stable
  self_stress_states: stability.self_stress_states
  mechanisms: stability.mechanisms
  force_densities: form.force_densities
  json: json.file
  glb: mesh.file
run: {ticks: 1}
