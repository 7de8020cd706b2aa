"""Names vulture takes for unused that are used (make lint's dead-code check).

typer registers the commands and the root callback by reference (cli/main.py, app.command(...));
yaml's dumper reads default_flow_style; the ROS 1 format's record codes and connection fields
are kept whole as the format defines them; a fit's result says how many endpoints it saw.
"""

from cli.datasets import list_datasets
from cli.main import _root
from pipeline.sensors.fit import FieldFit
from pipeline.sources.ros1_chunks import OP_CHUNK_INFO, Ros1Connection

list_datasets
_root
_root.version  # the --version option's parameter, read by its callback
FieldFit.n_endpoints
OP_CHUNK_INFO
Ros1Connection.md5sum
default_flow_style  # ruamel's YAML attribute, set in pipeline/nav2.py

# pytest's autouse fixtures and hooks, and http.server's hook, are called by name
from tests.conftest import _plain_typer, pytest_collection_modifyitems, pytest_configure
from tests.datasets import test_dataset_fetch

_plain_typer
pytest_collection_modifyitems
pytest_configure
test_dataset_fetch._hermetic
log_message
