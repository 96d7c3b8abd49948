load_from:
  - python_module:
      module_name: assets_defs
      working_directory: .
