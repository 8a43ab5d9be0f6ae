//! Mesh files: resolving the paths that real ROS descriptions use, and reading vertices.
//!
//! Paths may be relative (to the URDF's folder), absolute, `file://` URIs or
//! `package://NAME/rest` URIs. A `package://` URI is resolved against, in order:
//! the explicit package paths (`--package-path`), the URDF's folder and each of its parents,
//! and the entries of `ROS_PACKAGE_PATH`. For each search folder `S` the candidates are
//! `S/rest` when `S` is the package itself (its folder name is `NAME`, or its `package.xml`
//! names it `NAME`), and `S/NAME/rest`.
//!
//! Vertices are read with `stl_io` (binary and ASCII STL) and `tobj` (Wavefront OBJ).
//! Other formats (Collada `.dae`, ...) are reported as unsupported: give the link's shape
//! in the configuration's `[[collision.links]]` instead.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use nalgebra::Point3;

/// Where `package://` URIs are looked up.
#[derive(Debug, Clone, Default)]
pub struct PackageSearch {
    /// Folders given explicitly, searched first.
    pub package_paths: Vec<PathBuf>,
    /// The URDF's folder; it and its parents are searched next.
    pub urdf_dir: Option<PathBuf>,
    /// Entries of `ROS_PACKAGE_PATH`, searched last.
    pub ros_package_path: Vec<PathBuf>,
}

impl PackageSearch {
    /// Reads `ROS_PACKAGE_PATH` (colon-separated) from the environment.
    pub fn ros_package_path_from_env() -> Vec<PathBuf> {
        std::env::var_os("ROS_PACKAGE_PATH")
            .map(|value| {
                std::env::split_paths(&value)
                    .filter(|p| !p.as_os_str().is_empty())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Resolves a mesh filename from a URDF to an existing file.
    pub fn resolve(&self, filename: &str) -> Result<PathBuf, String> {
        let filename = filename.trim();
        if let Some(rest) = filename.strip_prefix("package://") {
            let (package, relative) = rest
                .split_once('/')
                .ok_or_else(|| format!("`{filename}` has no path after the package name"))?;
            if package.is_empty() || relative.is_empty() {
                return Err(format!("`{filename}` needs the form package://NAME/path"));
            }
            return self.resolve_package(package, relative);
        }
        let path = if let Some(rest) = filename.strip_prefix("file://") {
            PathBuf::from(rest)
        } else if let Some((scheme, _)) = filename.split_once("://") {
            return Err(format!("URI scheme `{scheme}://` is not supported"));
        } else {
            PathBuf::from(filename)
        };
        let path = match (&self.urdf_dir, path.is_relative()) {
            (Some(dir), true) => dir.join(path),
            _ => path,
        };
        if path.is_file() {
            Ok(path)
        } else {
            Err(format!("file {} does not exist", path.display()))
        }
    }

    fn resolve_package(&self, package: &str, relative: &str) -> Result<PathBuf, String> {
        let mut searched = Vec::new();
        let ancestors = self
            .urdf_dir
            .iter()
            .flat_map(|dir| dir.ancestors().map(Path::to_path_buf));
        let roots = self
            .package_paths
            .iter()
            .cloned()
            .chain(ancestors)
            .chain(self.ros_package_path.iter().cloned());
        for root in roots {
            if is_package(&root, package) {
                let candidate = root.join(relative);
                if candidate.is_file() {
                    return Ok(candidate);
                }
            }
            let candidate = root.join(package).join(relative);
            if candidate.is_file() {
                return Ok(candidate);
            }
            searched.push(root.display().to_string());
        }
        Err(format!(
            "package `{package}` file `{relative}` not found; searched: {} (add --package-path or ROS_PACKAGE_PATH)",
            if searched.is_empty() {
                "nothing".to_owned()
            } else {
                searched.join(", ")
            }
        ))
    }
}

/// Whether `dir` is the ROS package `name`: its folder is called `name`, or its
/// `package.xml` says `<name>name</name>`.
fn is_package(dir: &Path, name: &str) -> bool {
    if dir.file_name().is_some_and(|n| n == name) {
        return true;
    }
    std::fs::read_to_string(dir.join("package.xml"))
        .map(|xml| xml.contains(&format!("<name>{name}</name>")))
        .unwrap_or(false)
}

/// Reads every vertex of an STL or OBJ mesh, in the mesh's own frame and units.
pub fn read_vertices(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let vertices = match extension.as_str() {
        "stl" => read_stl(path)?,
        "obj" => read_obj(path)?,
        other => {
            return Err(format!(
                "mesh format `.{other}` is not supported (STL and OBJ are); give the link's capsules in the collision configuration"
            ));
        }
    };
    if vertices.is_empty() {
        return Err(format!("{} has no vertices", path.display()));
    }
    if let Some(bad) = vertices
        .iter()
        .find(|v| !v.coords.iter().all(|c| c.is_finite()))
    {
        return Err(format!("{} has a non-finite vertex {bad}", path.display()));
    }
    Ok(vertices)
}

fn read_stl(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    let file = File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut reader = BufReader::new(file);
    let mesh = stl_io::read_stl(&mut reader)
        .map_err(|e| format!("cannot read STL {}: {e}", path.display()))?;
    Ok(mesh
        .vertices
        .iter()
        .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
        .collect())
}

fn read_obj(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    let file = File::open(path).map_err(|e| format!("cannot open {}: {e}", path.display()))?;
    let mut reader = BufReader::new(file);
    let options = tobj::LoadOptions {
        triangulate: false,
        single_index: false,
        ignore_points: false,
        ignore_lines: false,
    };
    // Materials do not matter for the collision shape: never open .mtl files.
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Err(tobj::LoadError::GenericFailure)
    })
    .map_err(|e| format!("cannot read OBJ {}: {e}", path.display()))?;
    Ok(models
        .iter()
        .flat_map(|m| m.mesh.positions.chunks_exact(3))
        .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "sightline-robot-mesh-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn package_uri_resolves_against_an_ancestor_named_after_the_package() {
        let root = scratch("pkg");
        let pkg = root.join("my_description");
        std::fs::create_dir_all(pkg.join("urdf")).unwrap();
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        std::fs::write(pkg.join("meshes/a.stl"), b"solid a\nendsolid a\n").unwrap();
        let search = PackageSearch {
            urdf_dir: Some(pkg.join("urdf")),
            ..Default::default()
        };
        let found = search
            .resolve("package://my_description/meshes/a.stl")
            .unwrap();
        assert_eq!(found, pkg.join("meshes/a.stl"));
        let err = search
            .resolve("package://other_description/meshes/a.stl")
            .unwrap_err();
        assert!(err.contains("other_description"), "{err}");
    }

    #[test]
    fn relative_absolute_and_file_uris_resolve() {
        let dir = scratch("paths");
        std::fs::create_dir_all(dir.join("m")).unwrap();
        std::fs::write(dir.join("m/b.obj"), b"v 0 0 0\n").unwrap();
        let search = PackageSearch {
            urdf_dir: Some(dir.clone()),
            ..Default::default()
        };
        assert_eq!(search.resolve("m/b.obj").unwrap(), dir.join("m/b.obj"));
        let absolute = dir.join("m/b.obj").display().to_string();
        assert_eq!(search.resolve(&absolute).unwrap(), dir.join("m/b.obj"));
        assert_eq!(
            search.resolve(&format!("file://{absolute}")).unwrap(),
            dir.join("m/b.obj")
        );
        assert!(
            search
                .resolve("http://example.invalid/x.stl")
                .unwrap_err()
                .contains("http")
        );
        assert!(
            search
                .resolve("m/missing.stl")
                .unwrap_err()
                .contains("does not exist")
        );
    }

    #[test]
    fn unsupported_formats_are_named() {
        let dir = scratch("dae");
        std::fs::write(dir.join("x.dae"), b"<COLLADA/>").unwrap();
        let err = read_vertices(&dir.join("x.dae")).unwrap_err();
        assert!(err.contains(".dae"), "{err}");
    }
}
