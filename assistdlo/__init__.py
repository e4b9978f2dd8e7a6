"""AssistDLO: assistive bimanual teleoperation of deformable linear objects.

The package follows the data flow of the pipeline:

``perception``  RGB-D frames -> rope mask -> Voronoi trace -> fused 3D rope points
``assist``      rope points + human input -> intent -> PT / VA / SA-LB / SA-CBF commands
``io``          ROS 1 / ROS 2 bags and MCAP in, Foxglove MCAP and JSON summaries out
``sim``         seeded synthetic RGB-D rope scenes and the sample-trial recorder
``online``      the live runner (MuJoCo simulator, ROS 1 robot, Foxglove server)
``analysis``    study statistics and the heavy-elastica rope calibration
"""

from assistdlo.errors import AssistDLOError, InputError

__version__ = "0.1.0"
__all__ = ["AssistDLOError", "InputError", "__version__"]
