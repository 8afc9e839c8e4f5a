from teleop.cli import main

raise SystemExit(main())
