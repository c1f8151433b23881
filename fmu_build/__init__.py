"""Building the RoboFish FMUs, apart from running them (nothing here imports robofish_cosim).

One module per job:

- `errors`: `BuildError`, the one error type of every stage
- `sources`: where the model sources are, what an FMU is built from, its GUID
- `schema`: ``model.toml`` read and checked into a `Model` of scalar variables
- `header`: the generated ``variables.h`` (and the FMI 3.0 twin's ``variables3.h``)
- `model_xml`: the generated ``modelDescription.xml``
- `model_xml3`: the FMI 3.0 twin's ``modelDescription.xml`` (arrays, ``time``) and instantiation token
- `documentation`: ``documentation/index.html`` from ``doc.md`` and the variables
- `compile`: gcc against fmpy's FMI headers (release and sanitizer flags), and the
  MinGW-w64 cross compile for ``binaries/win64`` where that compiler is installed
- `pack`: the ``.fmu`` zip archive
- `pe`: the export and import tables of a Windows DLL
- `validate`: ``fmpy.validate_fmu`` on the archive; the win64 DLL's exports and imports
- `build`: one model or all of them (those of ``fmu_src/``, or of a user's ``--model-dir``),
  and the command line (``build_fmus.py``)
- `native_kernel`: the master's compiled stepping kernel (not an FMU) beside the FMUs
- `scaffold`: a new model folder from ``template/`` (``robofish new-fmu NAME``)
"""
from .build import build_all, build_model, build_model_dir, main, model_dir_folders
from .errors import BuildError
from .schema import Model, Scalar, load_model
from .sources import DEFAULT_OUT, SRC, model_folders

__all__ = ["BuildError", "DEFAULT_OUT", "Model", "SRC", "Scalar", "build_all", "build_model", "build_model_dir",
           "load_model", "main", "model_dir_folders", "model_folders"]
