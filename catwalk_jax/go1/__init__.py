"""The Go1 and its task: everything env.py steps, built once on the host.

  model          the MJCF on a heightfield, its MJX twin, ids, default pose, limits
  physics        PD torques and a jitted hold of the default pose
  sensing        frames, feet, heightmap contact checks (pure functions of MJX data)
  commands       velocity and heading commands
  rewards        Table I's reward terms, one small function each
  randomization  per-episode domain randomization and pushes
  observation    the policy and critic observation vectors from the physics state
  episode        a fresh episode: spawn pose, command, randomization, first observation
  env_types      EnvConfig (what experiments set), EnvStatic, EnvParams, EnvState
  build          make_env: terrain + model + ids + params -> Env
"""
