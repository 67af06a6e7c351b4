"""Training infrastructure around ppo.py's and dagger.py's train steps (train.py: the command line).

  config      typed configs, experiment files, key=value overrides, sweeps
  trainer     build a Trainer from a resolved config and run it in jitted chunks
  run_folder  the run folder's own files: out_dir checks, config.yaml, summary.json, policies
  checkpoint  orbax checkpoints of the whole train state, resumable bit for bit
  warm_start  init_from=: carry a policy (run folder or policy file) into a new run
  teacher     distill.teacher=: the distillation teacher's policy file, read and checked
  runlog      progress bar, TensorBoard and metrics.jsonl
  parallel    data-parallel training over local devices
  queue       the experiment queue: what each invocation does with each job (queue.py runs it)
  queue_file  the queue's YAML file: Job, Queue, their validation
"""
