"""flightctl's default parameters: the YAML files beside this file, installed as the package data of
``flightctl.params`` (see setup.py; :func:`flightctl.config.default_params_dir` finds them)."""
