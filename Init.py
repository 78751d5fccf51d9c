# VoxInspect (App side, also headless): register the scan formats; the importer lives in the package.
# FreeCAD runs this file with the Mod folder (this repository) on sys.path.
import FreeCAD

FreeCAD.addImportType("VoxInspect scan (*.ply *.pcd *.xyz *.asc *.pts *.e57)", "freecad_voxinspect.workbench.app.importer")
