# @package hydra.job_logging
# Hydra's default job logging (console and <run dir>/<command>.log), with the libraries'
# INFO lines (absl's MuJoCo and OpenGL backend notes, PyOpenGL's, matplotlib's "generated
# new fontManager" on a fresh machine, ...) kept out: the root logger passes warnings and
# errors, the project's own loggers (peg_torchrl.*: the robot link, the emulator) INFO too.
# A command prints its own lines only; every library's warnings still show.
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
  level: WARNING
  handlers: [console, file]
loggers:
  peg_torchrl:
    level: INFO
disable_existing_loggers: false
