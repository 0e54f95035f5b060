# @package hydra.job_logging
# Hydra's default job logging (console and <run dir>/<command>.log), with the libraries'
# start-up INFO lines (absl's MuJoCo and OpenGL backend notes, PyOpenGL's) kept out:
# a command prints its own lines only. Their warnings still show.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
  file:
    class: logging.FileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: INFO
  handlers: [console, file]
loggers:
  absl:
    level: WARNING
  OpenGL:
    level: WARNING
disable_existing_loggers: false
