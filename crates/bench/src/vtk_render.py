"""Renders one scene with VTK's GPU ray-cast mapper, offscreen, for `cvol-bench render`.

Usage: vtk_render.py SCENE.json VOLUME.f32 OUT.png
SCENE.json holds the volume's dimensions and spacing, the camera, the transfer function, the
mode and the frame size; VOLUME.f32 is the volume as raw little-endian float32, x fastest (NaN
already replaced by a transparent value). Prints a JSON line with the first render's time
(which uploads the volume), in seconds; then, for each "render" read from stdin, renders a frame
and prints its time; after "done", writes the frame and prints every time and VTK's version.
"""

import json
import os
import sys
import time

# Offscreen through EGL (Mesa's llvmpipe where there is no GPU); no X display needed.
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import numpy  # noqa: E402
import vtk  # noqa: E402
from vtk.util import numpy_support


def main():
    scene_path, volume_path, out_path = sys.argv[1:4]
    with open(scene_path) as handle:
        scene = json.load(handle)
    nx, ny, nz = scene["dimensions"]
    values = numpy.fromfile(volume_path, dtype="<f4")
    assert values.size == nx * ny * nz, "volume size does not match the dimensions"

    image = vtk.vtkImageData()
    image.SetDimensions(nx, ny, nz)
    image.SetSpacing(*scene["spacing"])
    image.SetOrigin(0.0, 0.0, 0.0)
    scalars = numpy_support.numpy_to_vtk(values, deep=True, array_type=vtk.VTK_FLOAT)
    image.GetPointData().SetScalars(scalars)

    mapper = vtk.vtkGPUVolumeRayCastMapper()
    mapper.SetInputData(image)
    if scene["mode"] == "mip":
        mapper.SetBlendModeToMaximumIntensity()
    else:
        mapper.SetBlendModeToComposite()
    # VTK's default sample distance (one world unit, one voxel at unit spacing), kept fixed
    # instead of adapted to the frame rate.
    mapper.SetAutoAdjustSampleDistances(False)
    mapper.SetSampleDistance(scene["sample_distance"])

    colors = vtk.vtkColorTransferFunction()
    for value, red, green, blue in scene["transfer_function"]["colors"]:
        colors.AddRGBPoint(value, red, green, blue)
    opacity = vtk.vtkPiecewiseFunction()
    for value, alpha in scene["transfer_function"]["opacity"]:
        opacity.AddPoint(value, alpha)
    volume_property = vtk.vtkVolumeProperty()
    volume_property.SetColor(colors)
    volume_property.SetScalarOpacity(opacity)
    volume_property.SetScalarOpacityUnitDistance(scene["transfer_function"]["unit_distance"])
    volume_property.SetInterpolationTypeToLinear()
    volume_property.ShadeOff()

    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(volume_property)

    renderer = vtk.vtkRenderer()
    renderer.SetBackground(*scene["background"])
    renderer.AddVolume(volume)
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(True)
    window.SetSize(scene["width"], scene["height"])
    window.AddRenderer(renderer)

    camera = renderer.GetActiveCamera()
    camera.SetPosition(*scene["camera"]["position"])
    camera.SetFocalPoint(*scene["camera"]["focal_point"])
    camera.SetViewUp(*scene["camera"]["view_up"])
    camera.SetViewAngle(scene["camera"]["view_angle"])
    renderer.ResetCameraClippingRange()

    def render():
        started = time.perf_counter()
        window.Render()
        window.WaitForCompletion()
        return time.perf_counter() - started

    def timed_render():
        # A changed camera, as in an interactive session, so no cached frame can be reused.
        camera.Modified()
        return render()

    first = render()
    print(json.dumps({"first_s": first}), flush=True)
    # One frame per "render" line until "done": the caller draws its own frames between VTK's,
    # so that both are timed in the same phase of a drifting machine.
    timed = []
    for command in sys.stdin:
        if command.strip() != "render":
            break
        timed.append(timed_render())
        print(json.dumps({"render_s": timed[-1]}), flush=True)

    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()
    grab.Update()
    writer = vtk.vtkPNGWriter()
    writer.SetFileName(out_path)
    writer.SetInputConnection(grab.GetOutputPort())
    writer.Write()
    print(json.dumps({"first_s": first, "render_s": timed, "vtk": vtk.vtkVersion.GetVTKVersion()}))


if __name__ == "__main__":
    main()
