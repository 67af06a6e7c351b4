# blind_rough with the randomization of what differs between Go1 units and models on top:
# joint damping and friction loss, armature, ground contact softness, torque limits and
# actuation latency (go1/randomization.py; ranges: docs/design.md). The critic sees every value
# drawn (privileged extras: an asymmetric actor-critic; the policy observes only the 48).
iterations: 1500
chunk_iterations: 25
checkpoint_every: 250
terrain:
  preset: blind_rough
env:
  commands:
    heading_command: true   # straight paths for the distance curriculum (legged_gym)
  privileged_extras: true
  randomization:
    damping: true
    frictionloss: true
    armature: true
    contact_softness: true
    torque_limit: true
    latency: true
ppo:
  num_envs: 4096
