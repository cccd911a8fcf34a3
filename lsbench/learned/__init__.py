"""The learned approximators' shared machinery, and the core's only torch imports.

- :mod:`lsbench.learned.budgets`: training budgets (torch-free: the CLI reads them);
- :mod:`lsbench.learned.in_force`: the budget and the options a cell runs with
  (torch-free: the runner keys cells by them, the boards show them);
- :mod:`lsbench.learned.json_state`: :class:`JsonStateMixin`, save and load through one
  JSON file for a model whose state is a small dict (torch-free: numpy-only plugins use it);
- :mod:`lsbench.learned.base`: :class:`TorchApproximator` and :class:`LearnedOptions`
  (torch is imported when a model is built, fitted or loaded, not at import);
- :mod:`lsbench.learned.features`: exact features in torch (survival, net maternity,
  log-Laplace transform, the Euler–Lotka estimate);
- :mod:`lsbench.learned.training`: the training loop;
- :mod:`lsbench.learned.checkpoints`: weights and metadata on disk.

This package imports nothing itself, so that importing a torch-free module of it loads
no torch.
"""
