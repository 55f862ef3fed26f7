# Jupyter Book 1 configuration of the tpf book.
# Build with `make book` (jupyter-book build book --all -W --keep-going): chapters are executed
# through jupyter-cache, so a chapter runs again only when its code changed, or when the Makefile
# cleared the cache because the library or the book's helpers changed; any warning or cell error
# fails the build.
# Nothing here needs the network: no launch or repository buttons, no analytics,
# and MathJax is served from the book itself (sphinx-mathjax-offline).

title: "tpf: sensorless angle tracking of a twisted polymeric fibre actuator"
author: tpf developers
copyright: "2024"
logo: ""

# Only files listed in _toc.yml are built; recordings and build output never are.
only_build_toc_files: true
exclude_patterns: [_build, recordings, "recordings/**", Thumbs.db, .DS_Store, "**.ipynb_checkpoints"]

execute:
  execute_notebooks: cache   # run a chapter only when its code changed (jupyter-cache)
  timeout: 300               # seconds per cell
  allow_errors: false        # an exception in any cell ...
  raise_on_error: true       # ... stops the build
  run_in_temp: false         # chapters run in book/, so relative paths work
  stderr_output: warn        # a cell that writes to stderr (a warning) fails the build (-W)
  exclude_patterns: []

parse:
  myst_enable_extensions:
    - amsmath
    - colon_fence
    - deflist
    - dollarmath
    - substitution
  myst_url_schemes: [mailto, http, https]
  myst_dmath_double_inline: true

bibtex_bibfiles:
  - references.bib

html:
  favicon: ""
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  extra_footer: "All measurements in this book come from a simulated rig (the <code>tpf</code> virtual rig)."
  baseurl: ""
  analytics:
    plausible_analytics_domain: ""
    google_analytics_id: ""
  comments:
    hypothesis: false
    utterances: false
  announcement: ""

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""
  deepnote_url: ""

repository:
  url: ""
  path_to_book: book
  branch: main

latex:
  latex_engine: xelatex
  use_jupyterbook_latex: true

sphinx:
  extra_extensions:
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    - sphinxcontrib.bibtex
    - sphinx-mathjax-offline   # the package's module name has hyphens
  # The book's own extension (_ext/rerun_viewer.py): the {rerun-viewer} directive, and the
  # rerun web viewer and the recordings it names copied into _static/rerun/ of the build.
  local_extensions:
    rerun_viewer: _ext
  config:
    bibtex_default_style: plain
    # The library's docstrings are numpydoc style.
    napoleon_google_docstring: false
    napoleon_numpy_docstring: true
    napoleon_use_rtype: false
    # Attributes sections as :ivar: fields, so NamedTuple fields (which autodoc
    # also documents) are not described twice.
    napoleon_use_ivar: true
    napoleon_preprocess_types: false
    autodoc_member_order: bysource
    autodoc_typehints: description
    autodoc_default_options:
      members: true
      show-inheritance: false
    add_module_names: false
    # No network: no intersphinx inventories are fetched.
    intersphinx_mapping: {}
    intersphinx_disabled_reftypes: ["*"]
    nb_ipywidgets_js: {}
    html_show_sourcelink: false
