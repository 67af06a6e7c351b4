"""From a trained run to a robot: the numpy policy runtime, export, and C MuJoCo checks.

  policy         run a policy.npz with numpy alone: Policy / VisionPolicy
  policy_format  the policy file format: constants, PolicyFileError, header and array checks
  numpy_layers   the actors' numpy layers: activations, SAME convolution, MLP, GRU cell
  observation    the 48-d policy observation from sensor readings: build_observation
  height_scan    a privileged-scan policy's 187-point height scan from a heightfield, numpy
  policy_file    write a trained actor as policy.npz
  export         a run folder -> policy.npz and policy.onnx:  python -m catwalk_jax.deploy.export
  onnx_export    policy.npz -> one self-contained policy.onnx (the `onnx` package's helpers)
  onnx_policy    run a policy.onnx with onnxruntime behind Policy's interface
  play           run a policy file in C MuJoCo:  python -m catwalk_jax.deploy.play policy=...
  mujoco_sim     play's scene, sensing and control loop in C MuJoCo
  viewer         the viewer's keyboard commands and play's video.mp4
  sim2sim        C MuJoCo against MJX for the same policy
"""
